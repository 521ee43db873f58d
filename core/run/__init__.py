"""Running an optimisation: the run and its evaluators (runner), its report (report), the
multi-seed study (study), the benchmark (bench) and the in-process command line (cli).

Names load on first use (the stub __init__.pyi lists them).
"""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
