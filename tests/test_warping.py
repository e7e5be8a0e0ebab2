import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")

from pvamvs.models.warping import relative_projection, warp_features


def test_identity_projection_reproduces_the_source():
    f = torch.randn(1, 4, 6, 7)
    rot = torch.eye(3)[None]
    trans = torch.zeros(1, 3)
    out = warp_features(f, rot, trans, torch.tensor([[0.5, 1.0, 2.0]]))
    assert out.shape == (1, 4, 3, 6, 7)
    for d in range(3):
        assert torch.allclose(out[:, :, d], f, atol=1e-5)


def test_warp_samples_where_the_plane_projects():
    """A pure x-translation camera: pixel x at depth d moves by f*b/d pixels."""
    h, w = 8, 16
    base = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w).expand(1, 1, h, w).contiguous()
    f_px, baseline = 10.0, 0.2
    K = torch.tensor([[f_px, 0, w / 2], [0, f_px, h / 2], [0, 0, 1.0]])
    P_ref = torch.eye(4)
    P_ref[:3, :3] = K
    E_src = torch.eye(4)
    E_src[0, 3] = -baseline
    P_src = torch.eye(4)
    P_src[:3, :3] = K
    P_src = P_src @ E_src
    rot, trans = relative_projection(P_ref[None], P_src[None])
    depths = torch.tensor([[1.0, 2.0, 4.0]])
    out = warp_features(base, rot, trans, depths)
    for i, d in enumerate(depths[0].tolist()):
        shift = -f_px * baseline / d
        expected = torch.arange(w, dtype=torch.float32) + shift
        inside = (expected >= 0) & (expected <= w - 1)
        got = out[0, 0, i, 3]
        assert torch.allclose(got[inside], expected[inside], atol=1e-4)
        assert torch.all(got[expected < -1] == 0)  # zeros padding outside


def test_relative_projection_matches_numpy_float64():
    rng = np.random.default_rng(3)
    P = np.tile(np.eye(4), (2, 1, 1))
    P[:, :3, :] = rng.normal(size=(2, 3, 4))
    rot, trans = relative_projection(torch.tensor(P[:1], dtype=torch.float32), torch.tensor(P[1:], dtype=torch.float32))
    rel = P[1] @ np.linalg.inv(P[0])
    assert np.allclose(rot.numpy()[0], rel[:3, :3], rtol=1e-4, atol=1e-5)
    assert np.allclose(trans.numpy()[0], rel[:3, 3], rtol=1e-4, atol=1e-5)
