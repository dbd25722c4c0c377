"""The physics: the toy's parameters, the study's Newton-Euler equations, their integration.

Data flows one way from here: parameters -> dynamics -> simulate -> (render | vision) -> fit /
sweep. The public names are re-exported by :mod:`gyrofit` itself.
"""
