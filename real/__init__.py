"""A real cell: an OpenCV camera, a dual-arm driver behind flatcell.control.DualArm, and a
calibration. No vendor driver ships here (see the README)."""
