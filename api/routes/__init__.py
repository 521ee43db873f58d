"""One router per resource: health, meta, workspaces, jobs, and the web page."""
