"""Reachability of a design's workspace: the hybrid sampled-FK-plus-IK estimate (hybrid), the
same estimate under task constraints (constrained) and the modes and defaults (modes). Names
load on first use (the stub __init__.pyi lists them), so reading the modes loads no kernel."""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
