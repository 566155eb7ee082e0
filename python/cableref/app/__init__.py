"""Composition roots: a cell's configuration, its runtime, the demos and the workflows that join
the procedure, the simulator, the PLC link and the reports."""
