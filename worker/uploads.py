"""The uploads part of the Redis store (worker.store.JobStore has it): an owner's workspaces
(targets and their grid, the summary, the file they were read from) under ws:{id}, and the
owner's uploads and their bytes under owner:{o}:uploads, for the quota. Storing and deleting
are the Lua scripts put_upload and delete_upload, which JobStore registers with the others."""

from __future__ import annotations

import io
import json
import uuid
from typing import Any

import numpy as np

from core.workspace import Workspace
from worker.errors import UploadQuotaExceeded, WorkspaceInUse
from worker.keys import P
from worker.keys import dumps as _j


class Uploads:
    """Workspace uploads; needs the client `r`, the `retention` and the two scripts."""

    r: Any
    retention: int
    _put_upload: Any
    _delete_upload: Any

    def put_workspace(
        self,
        owner: str,
        ws: Workspace,
        summary: dict[str, Any] | None = None,
        file: bytes | None = None,
        max_count: int = 0,
        max_bytes: int = 0,
    ) -> dict[str, Any]:
        """Store a whole workspace (targets and their grid) under a new id; its summary (ws's
        own, or the given one, e.g. with its placement and hints). file : the uploaded file
        it was built from, kept so that a job or a preview can place it anew. It expires
        after the retention time unless a live job uses it. Raises UploadQuotaExceeded
        when the owner's stored uploads would be more than max_count or take more than
        max_bytes (file and arrays; 0: no limit). Returns the summary with the owner's
        quota use after it (`quota`, not stored)."""
        wid = uuid.uuid4().hex
        buf = io.BytesIO()
        arrays = {"points": ws.points, "origin": ws.origin, "shape": np.asarray(ws.shape)}
        if ws.index is not None:
            arrays["index"] = ws.index
        np.savez(buf, allow_pickle=False, **arrays)
        summary = {"id": wid, **(summary if summary is not None else ws.to_dict())}
        meta = {
            "pitch": ws.pitch,
            "kind": ws.kind,
            "source": ws.source,
            "bodies": ws.bodies,
            "volume": ws.volume,
        }
        packed = buf.getvalue()
        size = len(packed) + len(file or b"")
        args = {
            "owner": owner,
            "summary": _j(summary),
            "meta": _j(meta),
            "wid": wid,
            "size": size,
            "has_file": file is not None,
            "retention": self.retention,
            "max_count": max_count,
            "max_bytes": max_bytes,
            "prefix": P,
        }
        kind, count, used = self._put_upload(
            keys=[f"{P}ws:{wid}", f"{P}owner:{owner}:uploads"],
            args=[_j(args), packed, file or b""],
        )
        if kind == b"quota":
            raise UploadQuotaExceeded(int(count), int(used), size, max_count, max_bytes)
        quota = {
            "uploads": int(count),
            "max_uploads": max_count,
            "bytes": int(used),
            "max_bytes": max_bytes,
        }
        return {**summary, "quota": quota}

    def upload_use(self, owner: str) -> tuple[int, int]:
        """(uploads, bytes) the owner has stored now (expired ones not counted)."""
        index = self.r.hgetall(f"{P}owner:{owner}:uploads")
        wids = [w.decode() for w in index]
        pipe = self.r.pipeline(transaction=False)
        for w in wids:
            pipe.exists(f"{P}ws:{w}")
        live = [w for w, e in zip(wids, pipe.execute(), strict=True) if e]
        return len(live), sum(int(index[w.encode()]) for w in live)

    def delete_workspace(self, owner: str, wid: str) -> bool:
        """Delete owner's upload wid; False when there is none. Raises WorkspaceInUse when
        a queued or running job holds it."""
        kind, users = self._delete_upload(
            keys=[f"{P}ws:{wid}", f"{P}ws:{wid}:jobs", f"{P}owner:{owner}:uploads"],
            args=[owner, wid],
        )
        if kind == b"busy":
            raise WorkspaceInUse(
                f"{users} queued or running jobs use this upload: cancel them or wait until "
                "they have finished"
            )
        return bool(kind == b"deleted")

    def workspace_summary(self, owner: str | None, wid: str) -> dict[str, Any] | None:
        """The summary of owner's workspace wid (None if missing or someone else's; owner
        None: whoever's it is)."""
        owner_b, summary = self.r.hmget(f"{P}ws:{wid}", ["owner", "summary"])
        if owner_b is None or (owner is not None and owner_b.decode() != owner):
            return None
        return json.loads(summary)

    def workspace_file(self, wid: str) -> bytes | None:
        """The file workspace wid was uploaded as (None: missing, or stored without it)."""
        data: bytes | None = self.r.hget(f"{P}ws:{wid}", "file")
        return data

    def summary_and_file(
        self, owner: str | None, wid: str
    ) -> tuple[dict[str, Any] | None, bytes | None]:
        """(workspace_summary, workspace_file) of wid; the file None too when the summary is
        (missing, or someone else's)."""
        summary = self.workspace_summary(owner, wid)
        return summary, self.workspace_file(wid) if summary is not None else None

    def workspace(self, wid: str) -> Workspace | None:
        meta, raw = self.r.hmget(f"{P}ws:{wid}", ["meta", "arrays"])
        if raw is None:
            return None
        a = np.load(io.BytesIO(raw), allow_pickle=False)
        return Workspace(
            points=a["points"],
            origin=a["origin"],
            shape=tuple(a["shape"].tolist()),
            index=a["index"] if "index" in a.files else None,
            **json.loads(meta),
        )
