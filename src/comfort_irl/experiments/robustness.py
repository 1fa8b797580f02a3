"""``comfort-irl robustness``'s study, which ``reproduce`` runs as its grid stage: it lives in
``pipeline.grid`` (a stage may not import an experiment); this name is kept for scripts that import it."""

from ..pipeline.grid import *  # noqa: F401,F403
from ..pipeline.grid import __all__  # noqa: F401
