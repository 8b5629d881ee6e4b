"""The participant side: the protocol phases, the per-throw requests, the learning engine and
the 3D recordings of throws."""
