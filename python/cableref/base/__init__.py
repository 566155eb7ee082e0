"""The base layer: errors, clocks, array and file helpers. It imports nothing else of cableref."""
