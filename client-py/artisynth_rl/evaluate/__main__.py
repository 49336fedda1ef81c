"""``python -m artisynth_rl.evaluate``: ``artisynth-rl evaluate`` without the console script."""

from __future__ import annotations

import sys

from .cli import main

sys.exit(main())
