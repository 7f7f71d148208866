"""Procedural motion: invariants with numbers (docs/procedural_motion.md)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from egopose.motion import (
    ACTIONS,
    ActionSpec,
    body_dims,
    bone_lengths,
    foot_slide,
    generate_dataset,
    generate_script,
    generate_sequence,
    joint_accelerations,
    joint_angles_deg,
    subject_for_seed,
)
from egopose.motion.skeleton import MAX_HEIGHT_M, MIN_HEIGHT_M

LOCOMOTION = ("walk", "run")
ACC_BOUND_MPS2 = 250.0  # any joint, any action (running swing legs are the worst, ~210)
ACC_BOUND_STILL_MPS2 = 100.0  # everything except walk/run (measured worst ~75: a kneeling knee)


def _positions(m):
    return m.forward_kinematics()[1]


def _scale(m) -> float:
    return m.meta["height_m"] / 1.70


def _frames(m, action: str) -> np.ndarray:
    return np.flatnonzero(np.asarray(m.meta["actions"]) == action)


def test_bone_lengths_constant_to_1e9(long_motions, per_action):
    for m in [*long_motions, *per_action.values()]:
        lengths = bone_lengths(m)
        expected = np.linalg.norm(m.skeleton.offsets_m, axis=1)
        expected[0] = 0.0
        assert np.abs(lengths - expected[None]).max() < 1e-9


def test_every_action_appears_in_a_long_sequence(long_motions):
    for m in long_motions:
        assert set(m.meta["actions"]) == set(ACTIONS)
        assert m.num_frames == 120 * 30


def test_joint_limits(long_motions, per_action):
    for m in [*long_motions, *per_action.values()]:
        a = joint_angles_deg(m)
        assert a["knee_flex"].min() >= 0.0 and a["knee_flex"].max() <= 150.0
        assert a["elbow_flex"].min() >= 0.0 and a["elbow_flex"].max() <= 150.0
        assert a["hip_flex"].max() <= 130.0
        assert np.abs(a["head_pitch"]).max() <= 70.0
        assert np.abs(a["head_yaw"]).max() <= 80.0
        assert a["hinge_offaxis"].max() < 1e-12  # knees and elbows are pure hinges


def test_nothing_goes_through_the_floor(long_motions, per_action):
    for m in [*long_motions, *per_action.values()]:
        assert _positions(m)[..., 1].min() > 0.0


def test_stance_foot_slide(long_motions):
    for m in long_motions:
        s = foot_slide(m)  # ToeBase/Toe_End below 3 cm while their foot is in stance
        assert s["frames"] > 1000
        assert s["mean_mps"] < 0.01 and s["p95_mps"] < 0.02
        low = foot_slide(m, use_contacts=False)  # any low foot point, stance or not
        assert low["mean_mps"] < 0.02


def test_accelerations_bounded(long_motions, per_action):
    for m in long_motions:
        acc = joint_accelerations(m)
        assert acc.max() < ACC_BOUND_MPS2
        labels = np.asarray(m.meta["actions"])[1:-1]
        still = ~np.isin(labels, LOCOMOTION)
        assert acc[still].max() < ACC_BOUND_STILL_MPS2
    for name, m in per_action.items():
        bound = ACC_BOUND_MPS2 if name in LOCOMOTION else ACC_BOUND_STILL_MPS2
        assert joint_accelerations(m).max() < bound, name


def test_segments_start_and_end_in_the_neutral_stance(per_action):
    """Every action starts and ends standing on the same feet, so segments chain smoothly."""
    neutral = _positions(per_action["idle"])[0]
    names = per_action["idle"].skeleton.names
    lower = [
        names.index(n) for n in names if "Leg" in n or "Foot" in n or "Toe" in n or n == "Hips"
    ]
    for name, m in per_action.items():
        p = _positions(m)
        np.testing.assert_allclose(p[0, lower], neutral[lower], atol=1e-4, err_msg=name)
        last = p[-1, lower] - p[-1, 0]
        R_last = m.forward_kinematics()[0][-1, 0]
        np.testing.assert_allclose(
            last @ R_last, (neutral[lower] - neutral[0]), atol=1e-4, err_msg=name
        )
        v_last = np.linalg.norm(p[-1] - p[-2], axis=-1).max() * m.fps
        assert v_last < 0.3, name


def test_sitting_pelvis_at_chair_height(per_action):
    m = per_action["sit"]
    hips_y = _positions(m)[:, 0, 1]
    lo = hips_y.min() / _scale(m)
    assert 0.42 <= lo <= 0.50
    (chair,) = m.meta["props"]
    assert chair["type"] == "chair" and chair["seat_height_m"] < hips_y.min()


@pytest.mark.parametrize("seed", [5, 11])
def test_deep_squat_pelvis_below_045(seed):
    m = generate_script([ActionSpec("squat")], seed=seed)
    assert _positions(m)[:, 0, 1].min() / _scale(m) < 0.45


def test_kneeling_knees_on_the_floor(per_action):
    names = per_action["kneel_one"].skeleton.names
    knees = [names.index("LeftLeg"), names.index("RightLeg")]
    one = _positions(per_action["kneel_one"])[:, knees, 1]
    assert one.min() < 0.03
    both = _positions(per_action["kneel_both"])[:, knees, 1]
    assert both.max(axis=1).min() < 0.03  # both knees down in the same frame


@pytest.mark.parametrize(("action", "speed_mps"), [("walk", 0.9), ("walk", 1.5), ("run", 3.0)])
def test_locomotion_speed_matches_request(action, speed_mps):
    params = {"speed_mps": speed_mps, "curvature_per_m": 0.0, "speed_jitter": 0.0}
    m = generate_script([ActionSpec(action, 9.0, params)], seed=4)
    i0, i1 = m.meta["segments"][0]["steady_frames"]
    hips = _positions(m)[:, 0][:, [0, 2]]
    measured = np.linalg.norm(hips[i1] - hips[i0]) / ((i1 - i0) / m.fps)
    assert abs(measured / speed_mps - 1.0) < 0.10


def test_turning_walk_speed_along_the_path():
    m = generate_script(
        [ActionSpec("walk", 9.0, {"speed_mps": 1.2, "curvature_per_m": 0.4})], seed=6
    )
    i0, i1 = m.meta["segments"][0]["steady_frames"]
    R, p = m.forward_kinematics()
    heading = np.unwrap(np.arctan2(R[:, 0, 0, 2], R[:, 0, 2, 2]))
    assert np.ptp(heading[i0:i1]) > np.deg2rad(10.0)  # it really turns
    from scipy.ndimage import uniform_filter1d

    path = uniform_filter1d(p[:, 0][:, [0, 2]], size=int(m.fps), axis=0)  # a stride-long mean
    length = np.linalg.norm(np.diff(path[i0:i1], axis=0), axis=-1).sum()
    assert abs(length / ((i1 - i0 - 1) / m.fps) / 1.2 - 1.0) < 0.10


def test_determinism():
    a, b = generate_sequence(7, 15.0), generate_sequence(7, 15.0)
    assert np.array_equal(a.local_rotations, b.local_rotations)
    assert np.array_equal(a.local_translations_m, b.local_translations_m)
    assert a.meta["actions"] == b.meta["actions"]
    c = generate_sequence(8, 15.0)
    assert not np.allclose(a.local_translations_m[:, 1:], c.local_translations_m[:, 1:])


def test_dataset_subjects_differ_and_are_adults():
    ms = generate_dataset(5, seed=3, duration_s=4.0)
    heights = [m.meta["height_m"] for m in ms]
    assert len(set(heights)) == 5
    assert all(MIN_HEIGHT_M <= h <= MAX_HEIGHT_M for h in heights)
    for m in ms:
        top = m.skeleton.names.index("HeadTop_End")
        standing_top = _positions(m)[0, top, 1]  # frame 0 is the neutral stance
        assert abs(standing_top - m.meta["height_m"]) < 0.02
    again = generate_dataset(5, seed=3, duration_s=4.0)
    assert all(
        np.array_equal(x.local_rotations, y.local_rotations) for x, y in zip(ms, again, strict=True)
    )


def test_subject_heights_span_the_range():
    heights = np.array([subject_for_seed(s).height_m for s in range(200)])
    assert heights.min() >= MIN_HEIGHT_M and heights.max() <= MAX_HEIGHT_M
    assert heights.min() < 1.56 and heights.max() > 1.89


def test_height_estimator_agrees_with_the_subject():
    from egopose.skeleton.height import estimate_standing_height
    from egopose.skeleton.rig_detection import detect_rig

    m = generate_sequence(12, 3.0)
    rig = detect_rig(m.skeleton)
    assert rig.name == "mixamo" and rig.head_top_joint == "HeadTop_End"
    est = estimate_standing_height(m, rig).height_m
    assert abs(est / m.meta["height_m"] - 1.0) < 0.02


def test_head_looks_around_up_and_down(per_action):
    a_up = joint_angles_deg(per_action["look_up"])
    a_down = joint_angles_deg(per_action["look_down"])
    a_around = joint_angles_deg(per_action["look_around"])
    assert a_up["head_pitch"].min() < -40.0
    assert a_down["head_pitch"].max() > 40.0
    assert np.abs(a_around["head_yaw"]).max() > 30.0


@pytest.mark.parametrize("action", ["reach", "wave", "point"])
def test_hands_come_in_front_of_the_face_or_chest(per_action, action):
    m = per_action[action]
    R, p = m.forward_kinematics()
    names = m.skeleton.names
    chest, head = names.index("Spine2"), names.index("Head")
    best = 0.0
    for hand in ("LeftHand", "RightHand"):
        rel = np.einsum("nji,nj->ni", R[:, chest], p[:, names.index(hand)] - p[:, chest])
        up_ok = (p[:, names.index(hand), 1] > p[:, chest, 1] - 0.15) & (
            p[:, names.index(hand), 1] < p[:, head, 1] + 0.35
        )
        best = max(best, float(np.max(np.where(up_ok, rel[:, 2], 0.0))))
    assert best > 0.15  # a hand 15+ cm in front of the chest, between chest and above the head


def test_generation_is_fast():
    generate_sequence(0, 5.0)  # warm caches
    t0 = time.perf_counter()
    m = generate_sequence(21, 60.0)
    elapsed = time.perf_counter() - t0
    assert m.num_frames == 1800
    assert elapsed < 1.0


def test_script_validation_names_the_bad_value():
    with pytest.raises(ValueError, match="unknown action 'fly'"):
        ActionSpec("fly")
    with pytest.raises(ValueError, match="unknown action 'fly'"):
        generate_sequence(0, 5.0, actions=["fly"])
    with pytest.raises(ValueError, match="too short"):
        generate_script([ActionSpec("walk", 1.0)])
    with pytest.raises(ValueError, match="side must be"):
        generate_script([ActionSpec("wave", 3.0, {"side": "middle"})])


def test_action_pool_is_respected():
    m = generate_sequence(2, 30.0, actions=["wave", "squat"])
    assert set(m.meta["actions"]) <= {"wave", "squat", "idle"}
    assert {"wave", "squat"} <= set(m.meta["actions"])


def test_contacts_and_segments_cover_every_frame(long_motions):
    m = long_motions[0]
    segs = m.meta["segments"]
    assert segs[0]["start_frame"] == 0 and segs[-1]["end_frame"] == m.num_frames
    assert all(a["end_frame"] == b["start_frame"] for a, b in zip(segs[:-1], segs[1:], strict=True))
    assert len(m.meta["contacts"]["LeftFoot"]) == m.num_frames
    dims = body_dims(subject_for_seed(1))
    assert dims.height_m == pytest.approx(m.meta["height_m"])


def test_bvh_round_trip(tmp_path):
    from egopose.skeleton.bvh_reader import load_bvh
    from egopose.skeleton.bvh_writer import write_bvh

    m = generate_sequence(9, 6.0)
    write_bvh(m, tmp_path / "m.bvh")
    back = load_bvh(tmp_path / "m.bvh", units_to_m=0.01, drop_root_jumps=False)
    assert back.fps == m.fps and back.num_frames == m.num_frames
    # Every joint keeps its name, Mixamo's HeadTop_End and *Toe_End leaves included.
    assert back.skeleton.names == m.skeleton.names
    assert np.abs(_positions(back) - _positions(m)).max() < 1e-5
