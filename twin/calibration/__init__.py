"""Calibration: fitting the twin to a rig's logs (excitation runs, locked axes,
output-error fits)."""
