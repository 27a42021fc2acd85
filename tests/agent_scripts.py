"""The scripts of ``agents/`` (a folder of scripts, not a package), imported in a test."""

import importlib
import sys
from pathlib import Path
from types import ModuleType

AGENTS = Path(__file__).resolve().parents[1] / "agents"


def agent_script(name: str) -> ModuleType:
    """``agents/<name>.py`` as a module; the folder is on the path only while it (and what it
    imports from its neighbours) loads."""
    sys.path.insert(0, str(AGENTS))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(AGENTS))
