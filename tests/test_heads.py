import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
import torch.nn.functional as F

from pvamvs.models.heads import photometric_confidence, soft_argmin


def reference_confidence(prob: torch.Tensor) -> torch.Tensor:
    """The public code's formulation: 4-wide average pool over padded depth, gathered at trunc(E[d])."""
    d = prob.shape[1]
    sum4 = 4 * F.avg_pool3d(F.pad(prob.unsqueeze(1), pad=(0, 0, 0, 0, 1, 2)), (4, 1, 1), stride=1).squeeze(1)
    idx = soft_argmin(prob, torch.arange(d, dtype=torch.float32)[None]).long()
    return torch.gather(sum4, 1, idx.unsqueeze(1)).squeeze(1)


def test_confidence_matches_pool_and_gather_formulation():
    g = torch.Generator().manual_seed(0)
    for scale in (0.5, 3.0, 20.0):
        prob = torch.softmax(torch.randn(2, 24, 9, 11, generator=g) * scale, dim=1)
        ours = photometric_confidence(prob)
        ref = reference_confidence(prob)
        assert torch.allclose(ours, ref, atol=1e-6), (scale, (ours - ref).abs().max())


def test_confidence_edges_count_missing_planes_as_zero():
    prob = torch.zeros(1, 16, 1, 2)
    prob[0, 0, 0, 0] = 1.0  # all mass on the first plane: idx 0, band -1..2
    prob[0, 15, 0, 1] = 1.0  # last plane: idx 15, band 14..17
    conf = photometric_confidence(prob)
    assert conf[0, 0, 0] == 1.0 and conf[0, 0, 1] == 1.0
    spread = torch.full((1, 16, 1, 1), 1 / 16)
    # E[d] = 7.5 -> idx 7 -> planes 6..9 -> 4/16
    assert abs(float(photometric_confidence(spread)) - 0.25) < 1e-6


def test_wider_confidence_band_sums_the_planes_around_the_estimate():
    spread = torch.full((1, 16, 1, 1), 1 / 16)  # idx 7
    assert abs(float(photometric_confidence(spread, band=8)) - 8 / 16) < 1e-6  # planes 4..11
    prob = torch.zeros(1, 16, 1, 1)
    prob[0, 3] = prob[0, 12] = 0.1  # E[d] = 7.5 with the rest on 7 and 8: just outside an 8-plane band
    prob[0, 7] = prob[0, 8] = 0.4
    assert abs(float(photometric_confidence(prob, band=8)) - 0.8) < 1e-6
    assert abs(float(photometric_confidence(prob, band=10)) - 1.0) < 1e-6  # planes 3..12
    assert torch.equal(photometric_confidence(prob, band=4), photometric_confidence(prob))
    with pytest.raises(ValueError, match="even"):
        photometric_confidence(prob, band=5)


def test_soft_argmin_is_expectation():
    prob = torch.tensor([0.25, 0.75]).view(1, 2, 1, 1)
    depth = soft_argmin(prob, torch.tensor([[1.0, 3.0]]))
    assert np.isclose(float(depth), 2.5)
