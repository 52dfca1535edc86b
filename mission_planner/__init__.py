"""mission_planner: terrain-aware fixed-wing route planning (DCA*PSO) and MAVLink missions."""

__version__ = "0.1.0"
