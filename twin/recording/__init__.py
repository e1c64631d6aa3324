"""rerun recordings: the recorder, the 3D rig geometry, and offline replay."""
