"""The profiling float of the paper's Section 3.4 as a small library: its parameters (Table 6),
its vertical phase machine and the integration of its drift in any current (a function of
position, depth and time: the modelled field is one). Nothing here reads a database."""

from .dynamics import (BOTTOM_FRACTION, MAX_DT_S, FloatDynamics, FloatParameters, Phase,
                       Trajectory, check_dt, load_parameters, neutral_depth,
                       pairwise_separation, rk4_vertical, simulate, terminal_velocity,
                       vertical_acceleration)

__all__ = ["BOTTOM_FRACTION", "MAX_DT_S", "FloatDynamics", "FloatParameters", "Phase",
           "Trajectory", "check_dt", "load_parameters", "neutral_depth", "pairwise_separation",
           "rk4_vertical", "simulate", "terminal_velocity", "vertical_acceleration"]
