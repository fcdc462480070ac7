"""Retrace navigation core: pure maths for appearance-based route following.

Zhang & Kleeman, "Robust Appearance Based Visual Route Following for Navigation in Large
Scale Outdoor Environments", IJRR 2009. No I/O, no clock, no threads: every function takes
state and inputs and returns new state.

Modules (see each docstring): `camera` (camera file, remap tables), `image` (unwarp, patch
normalisation, templates), `icc` (Eq. 9, peaks, parabola fits), `selection` (teaching log ->
references), `route`, `localisation` (Markov filter), `orientation` (Kalman filter, Appendix
A), `steering` (Eq. 16), `matsumoto` (baseline), `navigator` (the per-frame step),
`convergence` (Figs. 6-8), `params`, `errors`, `types`.
"""
