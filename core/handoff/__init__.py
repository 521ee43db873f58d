"""Handing a design on: motor sizing, the pose table, the robot as CAD (export),
report.html (html), the sensitivity table (sensitivity) and runs side by side (compare).

Names load on first use (the stub __init__.pyi lists them).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
