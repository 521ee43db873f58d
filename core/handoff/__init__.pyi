from .poses import pose_columns as pose_columns
from .poses import pose_rows as pose_rows
from .poses import write_poses_csv as write_poses_csv
from .sizing import motor_sizing as motor_sizing
from .sizing import worst_case_torques as worst_case_torques
