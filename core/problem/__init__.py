"""Design problems: the robot and its design vector, the problem (workspace, objective,
penalty fitness), the objectives, the cheap previews of a problem, and the built-in problems
(builtins). Names load on first use
(the stub __init__.pyi lists them), so reading an objective's name loads no engine."""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
