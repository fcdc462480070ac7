"""Retrace navigation core: pure maths for appearance-based route following.

Zhang & Kleeman, "Robust Appearance Based Visual Route Following for Navigation in Large
Scale Outdoor Environments", IJRR 2009. No I/O, no clock, no threads: every function takes
state and inputs and returns new state.
"""
