"""The repository root on ``sys.path`` (the study drivers in ``studies/`` are imported by tests);
the seeding and threads fixture is in the root ``conftest.py``, shared with the doctests."""
from __future__ import annotations

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
