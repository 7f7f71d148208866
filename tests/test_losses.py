"""The losses of paper 3.4: reference values, zero at ground truth, gradients, stages."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from jaxtyping import TypeCheckError

from egopose.camera import FisheyeCamera
from egopose.features.pose_volume import HEAD_TO_CAMERA_M, camera_pose_from_head
from egopose.losses import (
    LossWeights,
    PosePrediction,
    PoseTarget,
    bone_lengths_m,
    distance_transform,
    loss_consistency,
    loss_data,
    loss_orthogonality,
    loss_symmetry,
    total_loss,
)
from egopose.skeleton.keypoints import BONES, KEYPOINTS, SYMMETRIC_BONE_PAIRS, keypoint_index

HEAD = keypoint_index("head")
CAMERA = FisheyeCamera.from_fov(64, 64, 180.0)

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong type or shape is caught at
# the call (TypeCheckError, naming the parameter) before the function's own ValueError.
REJECTED = (ValueError, TypeCheckError)

# A symmetric standing body, body-local frame (x = wearer's left, y up, z forward), metres.
_LEFT = {
    "shoulder": (0.18, 0.45, 0.0),
    "elbow": (0.22, 0.18, 0.05),
    "wrist": (0.20, -0.05, 0.25),
    "hip": (0.10, 0.0, 0.0),
    "knee": (0.11, -0.43, 0.03),
    "ankle": (0.11, -0.84, 0.0),
    "toe": (0.12, -0.90, 0.14),
}
_CENTRE = {"head": (0.0, 0.66, 0.03), "neck": (0.0, 0.50, 0.0), "spine": (0.0, 0.22, 0.0)}


def symmetric_body() -> np.ndarray:
    kp = np.zeros((17, 3))
    for name, xyz in _CENTRE.items():
        kp[keypoint_index(name)] = xyz
    for part, (x, y, z) in _LEFT.items():
        kp[keypoint_index("left_" + part)] = (x, y, z)
        kp[keypoint_index("right_" + part)] = (-x, y, z)
    return kp


def batch_of_bodies(B: int, seed: int = 0) -> torch.Tensor:
    """Symmetric bodies, each rigidly moved (symmetry is kept by rotations and translations)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(B):
        a = rng.normal(size=3) * 0.3
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        th = np.linalg.norm(a)
        R = np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * K @ K
        out.append(symmetric_body() @ R.T + rng.normal(size=3) * 0.05)
    return torch.tensor(np.stack(out), dtype=torch.float64)


def head_pose(B: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Looking 37° down at the body, orthonormal."""
    f = torch.tensor([[0.0, -0.6, 0.8]], dtype=torch.float64).repeat(B, 1)
    u = torch.tensor([[0.0, 0.8, 0.6]], dtype=torch.float64).repeat(B, 1)
    return f, u


def projections(kp: torch.Tensor, f: torch.Tensor, u: torch.Tensor, camera=CAMERA):
    R, p = camera_pose_from_head(kp[:, HEAD], f, u, HEAD_TO_CAMERA_M)
    return camera.project((kp - p[:, None]) @ R)


# ---- L_d -----------------------------------------------------------------------------------


def test_data_loss_is_the_sum_of_absolute_errors() -> None:
    kp = batch_of_bodies(2)
    f, u = head_pose(2)
    assert torch.equal(loss_data(kp, kp, f, u, f, u), torch.zeros(2, dtype=torch.float64))
    delta = torch.zeros_like(kp)
    delta[0, 3, 1] = 0.10
    delta[1] = -0.01
    got = loss_data(kp + delta, kp)
    torch.testing.assert_close(got, torch.tensor([0.10, 0.51], dtype=torch.float64))
    f2 = f + torch.tensor([0.1, -0.2, 0.0], dtype=torch.float64)
    got = loss_data(kp + delta, kp, f2, u * 1.5, f, u)
    head = 0.3 + 0.5 * torch.tensor([1.4, 1.4], dtype=torch.float64)
    torch.testing.assert_close(got, torch.tensor([0.10, 0.51], dtype=torch.float64) + head)


def test_data_loss_wants_all_head_vectors_or_none() -> None:
    kp = batch_of_bodies(1)
    f, u = head_pose(1)
    with pytest.raises(ValueError, match=r"missing \['f_gt', 'u_gt'\]"):
        loss_data(kp, kp, f, u)
    with pytest.raises(REJECTED, match="kp_gt"):
        loss_data(kp, kp[:, :16])


# ---- L_o -----------------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.floats(0.0, 2 * math.pi))
def test_orthogonality_is_zero_for_orthonormal_pairs(axis: list[float], angle: float) -> None:
    a = torch.tensor(axis, dtype=torch.float64)
    if float(a.norm()) < 1e-3:
        a = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    f = a / a.norm()
    helper = torch.tensor([1.0, 0.0, 0.0] if abs(float(f[0])) < 0.9 else [0.0, 1.0, 0.0])
    e1 = torch.linalg.cross(f, helper.double())
    e1 = e1 / e1.norm()
    e2 = torch.linalg.cross(f, e1)
    u = math.cos(angle) * e1 + math.sin(angle) * e2
    assert float(loss_orthogonality(f[None], u[None])[0]) < 1e-12


def test_orthogonality_reference_values() -> None:
    f = torch.tensor([[2.0, 0, 0], [0, 0, 1], [0.6, 0.8, 0]])
    u = torch.tensor([[1.0, 1, 0], [0, 0.5, 0.5], [0, 0, 1]])
    # |f·u| + |‖f‖²-1| + |‖u‖²-1|: (2+3+1), (0.5+0+0.5), (0+0+0)
    torch.testing.assert_close(loss_orthogonality(f, u), torch.tensor([6.0, 1.0, 0.0]))


# ---- L_s -----------------------------------------------------------------------------------


def test_symmetry_is_zero_for_symmetric_bodies_and_measures_length_differences() -> None:
    kp = batch_of_bodies(4)
    assert float(loss_symmetry(kp).abs().max()) < 1e-12
    assert len(SYMMETRIC_BONE_PAIRS) == 7
    lengths = bone_lengths_m(kp)
    i = BONES.index(("left_hip", "left_knee"))
    torch.testing.assert_close(
        lengths[:, i], torch.full((4,), math.dist(_LEFT["hip"], _LEFT["knee"])).double()
    )
    # Move the left wrist 5 cm along the forearm: only the forearm pair changes, by 5 cm.
    elbow, wrist = keypoint_index("left_elbow"), keypoint_index("left_wrist")
    longer = kp.clone()
    d = kp[:, wrist] - kp[:, elbow]
    longer[:, wrist] += 0.05 * d / d.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(loss_symmetry(longer), torch.full((4,), 0.05).double())


def test_symmetry_gradient_is_finite_for_a_zero_length_bone() -> None:
    kp = batch_of_bodies(1)
    kp[0, keypoint_index("left_toe")] = kp[0, keypoint_index("left_ankle")]
    kp.requires_grad_()
    loss_symmetry(kp).sum().backward()
    assert torch.isfinite(kp.grad).all()


# ---- distance transform --------------------------------------------------------------------


def test_distance_transform_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    mask = rng.random((3, 17, 23)) > 0.97
    mask[2] = False
    got = distance_transform(torch.from_numpy(mask))
    assert got.dtype == torch.float32 and got.shape == (3, 17, 23)
    rows, cols = np.mgrid[:17, :23]
    for b in range(2):
        fg = np.argwhere(mask[b])
        d = np.hypot(rows[..., None] - fg[:, 0], cols[..., None] - fg[:, 1]).min(axis=-1)
        np.testing.assert_allclose(got[b].numpy(), d, rtol=1e-6, atol=1e-4)
    assert torch.all(got[2] == math.hypot(17, 23))  # no foreground: farther than anything
    float_mask = distance_transform(torch.from_numpy(mask).float() * 0.8)
    torch.testing.assert_close(float_mask, got)


# ---- L_c -----------------------------------------------------------------------------------


def _disc_mask(uv: torch.Tensor, valid: torch.Tensor, radius_px: float, size: int = 64):
    rows, cols = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    mask = torch.zeros(uv.shape[0], size, size, dtype=torch.bool)
    for b in range(uv.shape[0]):
        for k in range(uv.shape[1]):
            if valid[b, k]:
                d = torch.hypot(cols - uv[b, k, 0], rows - uv[b, k, 1])
                mask[b] |= d <= radius_px
    return mask


def test_consistency_is_zero_when_every_projection_lands_on_the_mask() -> None:
    kp = batch_of_bodies(3)
    f, u = head_pose(3)
    uv, valid = projections(kp, f, u)
    assert 3 <= int(valid.sum(dim=1).min()) and int(valid.sum(dim=1).max()) < 17
    assert not bool(valid[:, HEAD].any())  # the head joint is behind the camera
    dist = distance_transform(_disc_mask(uv, valid, 2.0))
    lc = loss_consistency(kp, f, u, dist, CAMERA)
    assert float(lc.abs().max()) < 1e-5


def test_consistency_reads_the_distance_bilinearly_and_truncates() -> None:
    kp = batch_of_bodies(2)
    f, u = head_pose(2)
    uv, valid = projections(kp, f, u)
    # A linear distance field: bilinear interpolation reproduces it exactly between centres.
    rows, cols = torch.meshgrid(torch.arange(64.0), torch.arange(64.0), indexing="ij")
    dist = (0.25 * cols + 0.1 * rows).expand(2, 64, 64)
    q = 9.0
    want = torch.where(valid, (0.25 * uv[..., 0] + 0.1 * uv[..., 1]).clamp(max=q), 0.0).sum(1)
    got = loss_consistency(kp, f, u, dist, CAMERA, truncation_px=q)
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-6)
    assert bool((0.25 * uv[..., 0] + 0.1 * uv[..., 1] > q)[valid].any())  # truncation exercised
    # Keypoints outside the view contribute 0: look straight up, nothing of the body is seen.
    up_f = torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64).repeat(2, 1)
    up_u = torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64).repeat(2, 1)
    _, seen = projections(kp, up_f, up_u)
    assert not bool(seen.any())
    assert torch.equal(loss_consistency(kp, up_f, up_u, dist, CAMERA), torch.zeros(2).double())


def test_consistency_gradients_are_finite_exact_and_pull_keypoints_onto_the_mask() -> None:
    kp = batch_of_bodies(2)
    f, u = head_pose(2)
    rows, cols = torch.meshgrid(torch.arange(64.0), torch.arange(64.0), indexing="ij")
    smooth = (0.004 * (cols - 30.3) ** 2 + 0.003 * (rows - 40.7) ** 2).double().expand(2, 64, 64)
    args = (kp.clone().requires_grad_(), f.clone().requires_grad_(), u.clone().requires_grad_())
    assert torch.autograd.gradcheck(
        lambda a, b, c: loss_consistency(a, b, c, smooth, CAMERA, truncation_px=1e3),
        args,
        eps=1e-6,
        atol=1e-5,
    )
    # A real mask: the left wrist 15 cm off to the left; a small step against the gradient helps.
    uv, valid = projections(kp, f, u)
    mask = _disc_mask(uv, valid, 2.0)
    k = keypoint_index("left_wrist")
    assert bool(valid[0, k])
    off = kp.clone()
    off[0, k, 0] += 0.15
    dist = distance_transform(mask)
    x = off.clone().requires_grad_()
    before = loss_consistency(x, f, u, dist, CAMERA)
    before.sum().backward()
    assert torch.isfinite(x.grad).all()
    assert float(before[0].detach()) > 2.0
    assert float(x.grad[0, k].norm()) > 0
    step = off - 1e-2 * x.grad / x.grad.norm()
    after = loss_consistency(step, f, u, dist, CAMERA)
    assert float(after[0]) < float(before[0].detach())


def test_consistency_rejects_a_distance_map_of_another_resolution() -> None:
    kp = batch_of_bodies(1)
    f, u = head_pose(1)
    with pytest.raises(ValueError, match="camera is 64x64"):
        loss_consistency(kp, f, u, torch.zeros(1, 32, 32), CAMERA)
    with pytest.raises(ValueError, match="truncation_px"):
        loss_consistency(kp, f, u, torch.zeros(1, 64, 64), CAMERA, truncation_px=0.0)


# ---- total ---------------------------------------------------------------------------------


def _target(kp: torch.Tensor, f: torch.Tensor, u: torch.Tensor, mask=None) -> PoseTarget:
    dist = None if mask is None else distance_transform(mask).double()
    return PoseTarget(kp, f, u, dist, CAMERA if mask is not None else None)


def test_total_loss_is_zero_at_ground_truth() -> None:
    kp = batch_of_bodies(3)
    f, u = head_pose(3)
    uv, valid = projections(kp, f, u)
    target = _target(kp, f, u, _disc_mask(uv, valid, 2.0))
    for stage in (1, 2):
        loss, terms = total_loss(PosePrediction(kp, f, u), target, LossWeights(), stage=stage)
        assert float(loss) < 1e-5
        assert terms["total"] < 1e-5 and terms["consistency"] < 1e-4


def test_total_loss_weights_the_terms_as_the_paper() -> None:
    kp = batch_of_bodies(2)
    f, u = head_pose(2)
    uv, valid = projections(kp, f, u)
    target = _target(kp, f, u, _disc_mask(uv, valid, 2.0))
    torch.manual_seed(0)
    kp_p = (kp + 0.03 * torch.randn_like(kp)).requires_grad_()
    f_p = (f + 0.1 * torch.randn_like(f)).requires_grad_()
    u_p = (u + 0.1 * torch.randn_like(u)).requires_grad_()
    w = LossWeights()
    loss, terms = total_loss(PosePrediction(kp_p, f_p, u_p), target, w, stage=1)
    l_d = loss_data(kp_p, kp, f_p, u_p, f, u)
    l_o = loss_orthogonality(f_p, u_p)
    l_s = loss_symmetry(kp_p)
    l_c = loss_consistency(kp_p, f_p, u_p, target.dist_px, CAMERA)
    want = (l_d + 0.01 * l_o + 0.01 * l_s + 0.001 * l_c).mean()
    torch.testing.assert_close(loss, want)
    assert terms["data"] == pytest.approx(float(l_d.detach().mean()))
    assert terms["data_body"] + terms["data_head"] == pytest.approx(terms["data"])
    assert terms["orthogonality"] == pytest.approx(float(l_o.detach().mean()))
    assert terms["symmetry"] == pytest.approx(float(l_s.detach().mean()))
    assert terms["consistency"] == pytest.approx(float(l_c.detach().mean()))
    assert terms["consistency"] > 0
    assert terms["total"] == pytest.approx(float(want.detach()))
    loss.backward()
    for t in (kp_p, f_p, u_p):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0


def test_stage_two_drops_the_head_terms_and_fixes_the_head() -> None:
    kp = batch_of_bodies(2)
    f, u = head_pose(2)
    uv, valid = projections(kp, f, u)
    target = _target(kp, f, u, _disc_mask(uv, valid, 2.0))
    kp_p = (kp + 0.02).requires_grad_()
    f_p = (f + torch.tensor([0.2, 0.1, 0.0]).double()).requires_grad_()
    u_p = (u * 1.3).requires_grad_()
    loss2, terms2 = total_loss(PosePrediction(kp_p, f_p, u_p), target, stage=2)
    assert "orthogonality" not in terms2 and "data_head" not in terms2
    assert terms2["data"] == pytest.approx(17 * 3 * 0.02)
    loss2.backward()
    assert f_p.grad is None and u_p.grad is None  # the head is fixed from stage 1
    loss1, terms1 = total_loss(PosePrediction(kp_p, f_p, u_p), target, stage=1)
    assert terms1["data_head"] > 0.5 and float(loss1.detach()) > float(loss2.detach())
    # Without a mask, stage 2 needs no head at all.
    no_mask = _target(kp, f, u)
    loss, terms = total_loss(PosePrediction(kp_p), no_mask, stage=2)
    assert "consistency" not in terms and float(loss.detach()) == pytest.approx(17 * 3 * 0.02)


def test_total_loss_rejects_bad_inputs() -> None:
    kp = batch_of_bodies(1)
    f, u = head_pose(1)
    target = _target(kp, f, u)
    with pytest.raises(ValueError, match="stage"):
        total_loss(PosePrediction(kp, f, u), target, stage=3)
    with pytest.raises(ValueError, match=r"pred\.f"):
        total_loss(PosePrediction(kp), target, stage=1)
    with pytest.raises(ValueError, match="PoseTarget.camera"):
        PoseTarget(kp, f, u, torch.zeros(1, 64, 64), None)


@pytest.mark.parametrize("field", ["orthogonality", "symmetry", "consistency", "truncation_px"])
def test_loss_weights_validate_and_round_trip(field: str) -> None:
    w = LossWeights()
    assert (w.orthogonality, w.symmetry, w.consistency, w.truncation_px) == (0.01, 0.01, 0.001, 20)
    assert LossWeights.from_dict(w.to_dict()) == w
    with pytest.raises(ValueError, match=f"LossWeights.{field}"):
        LossWeights(**{field: -1.0})
    with pytest.raises(ValueError, match="unknown"):
        LossWeights.from_dict({"alpha": 1.0})


def test_keypoint_names_used_by_the_tests_exist() -> None:
    assert set(_CENTRE) | {side + p for p in _LEFT for side in ("left_", "right_")} == set(
        KEYPOINTS
    )
