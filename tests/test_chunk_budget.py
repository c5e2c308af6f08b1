"""The Gaussian-mixture KL is the same, bit for bit, however the shared chunk budget splits it."""

from __future__ import annotations

import pytest
import torch as th

from sb3_scic.common import chunking
from sb3_scic.influence import gaussian_mixture_mutual_information


@pytest.mark.parametrize("with_point_mass", [False, True])
def test_the_mixture_kl_does_not_depend_on_the_chunk_budget(with_point_mass: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    generator = th.Generator().manual_seed(0)
    mean = th.randn(37, 16, 3, generator=generator)
    var = 0.1 + th.rand(37, 16, 3, generator=generator)
    logit = th.randn(37, 16, 3, generator=generator) if with_point_mass else None
    results = []
    # One mixture per chunk, 5 per chunk (the last one short), and all 37 in one.
    for budget in (16 * 16 * 3, 5 * 16 * 16 * 3, 1 << 30):
        monkeypatch.setitem(chunking.CHUNK_ELEMENTS, "cpu", budget)
        results.append(gaussian_mixture_mutual_information(mean, var, zero_logit=logit))
    assert results[0].shape == (37,) and bool((results[0] != 0).all())
    for other in results[1:]:
        assert th.equal(results[0], other)
