"""The MRobot application above the engine: its scenarios (scenarios.py), figures and video
(plots/), the render pool (render.py), parameter sweeps (sweep.py), system files (systems/) and
waypoint paths (paths/). Nothing below it imports it. Nothing is imported here."""
