"""What the job store refuses, as exceptions the API turns into its answers (429, 409, 422)."""

from __future__ import annotations


class QuotaExceeded(Exception):
    """The owner already has as many queued or running jobs as allowed."""

    def __init__(self, active: int, limit: int):
        super().__init__(
            f"{active} of your jobs are queued or running and the limit is {limit}; "
            "submit again when one has finished"
        )
        self.active, self.limit = active, limit


class BudgetExceeded(Exception):
    """The owner's queued and running jobs would together ask for more work than allowed."""

    def __init__(self, used: int, work: int, limit: int):
        super().__init__(
            f"your queued and running jobs ask for {used:,} target evaluations (population x "
            f"generations x targets) and this one for {work:,}: together over your budget of "
            f"{limit:,}; submit again when some have finished, or make this one smaller"
        )
        self.used, self.work, self.limit = used, work, limit


class UploadQuotaExceeded(Exception):
    """The owner's stored uploads are at their count or size limit."""

    def __init__(self, uploads: int, used: int, size: int, max_count: int, max_bytes: int):
        super().__init__(
            f"your {uploads} stored uploads take {used} bytes; with this one of {size} bytes "
            f"that is over your quota of {max_count or 'any number of'} uploads and "
            f"{max_bytes or 'any number of'} bytes: delete one (DELETE /v1/workspaces/{{id}}) "
            "or wait until an unused one expires"
        )


class WorkspaceInUse(Exception):
    """A queued or running job holds the upload."""


class WorkspaceGone(Exception):
    """The job's uploaded workspace expired or was deleted before the job was created."""
