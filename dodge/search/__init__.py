"""The dodge search (DESIGN.md §3 "Per query", §4): grid, retiming, pruning, evaluation."""
from .config import SearchConfig  # noqa: F401
from .engine import Engine  # noqa: F401
from .grid import GridConfig, build_grids  # noqa: F401
from .result import DodgeResult  # noqa: F401
from .state import State, initial_state  # noqa: F401
