"""
One budget for every computation split into chunks: how many elements its largest temporary tensor may hold.

On CPU large temporaries cost more in allocation (page faults) than in arithmetic, so chunks are small; on
an accelerator kernel launches dominate instead, so chunks are large. The influence estimator scores (and
trains its statistics networks on) ``budget // elements per state`` states at a time, and the Gaussian-
mixture KL takes ``budget // (K * K * D)`` mixtures at a time.

The value is part of the results, not only of the speed: the statistics networks' loss is accumulated chunk
by chunk (its first chunk also sets MINE's moving average), so another CPU budget trains the estimator to
other bits (``tests/test_reference_outputs.py`` fails with 1 << 18). The mixture KL's chunks are independent:
its result does not depend on the budget (``tests/test_chunk_budget.py``).
"""

from __future__ import annotations

import torch as th

#: Elements of the largest temporary per chunk, on CPU and on an accelerator.
CHUNK_ELEMENTS = {"cpu": 1 << 19, "accelerator": 1 << 27}


def chunk_elements(device: th.device) -> int:
    """
    The chunk budget for a device.

    :param device: where the computation runs
    :return: the number of elements of the largest temporary tensor of one chunk
    """
    return CHUNK_ELEMENTS["cpu" if device.type == "cpu" else "accelerator"]
