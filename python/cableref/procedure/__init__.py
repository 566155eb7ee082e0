"""The look-and-move referencing procedure (paper sections 3.1 to 3.3, 4.3)."""
