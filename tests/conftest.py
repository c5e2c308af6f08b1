"""Shared test settings."""

from __future__ import annotations

import torch as th

# Tests run in parallel on a 2-core machine: one thread per worker avoids oversubscription.
th.set_num_threads(1)
