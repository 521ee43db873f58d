"""Handing a design on: motor sizing, the pose table and the robot as CAD (issue 21)."""

from core.handoff.poses import POSE_COLUMNS, pose_rows, write_poses_csv
from core.handoff.sizing import motor_sizing, worst_case_torques

__all__ = ["POSE_COLUMNS", "motor_sizing", "pose_rows", "worst_case_torques", "write_poses_csv"]
