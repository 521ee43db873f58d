"""Handing a design on (issue 21): motor sizing, the pose table, the robot as CAD (export),
report.html (html), the sensitivity table (sensitivity) and runs side by side (compare)."""

from core.handoff.poses import pose_columns, pose_rows, write_poses_csv
from core.handoff.sizing import motor_sizing, worst_case_torques

__all__ = ["motor_sizing", "pose_columns", "pose_rows", "worst_case_torques", "write_poses_csv"]
