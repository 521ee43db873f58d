"""One router per resource: health, workspaces, jobs."""
