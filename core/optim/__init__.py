"""Ask/tell optimisers (base, eda, ga, library) and their one registry (registry):
ALGORITHMS, DEFAULT_ALGORITHM and make(). Names load on first use (the stub __init__.pyi
lists them), so reading the registry loads no optimiser."""

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)
