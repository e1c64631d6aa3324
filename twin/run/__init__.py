"""Running a controller against a rig: the closed-loop runner, its run log and scenarios."""
