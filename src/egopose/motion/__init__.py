"""Procedural motion: the embedded default data source (docs/procedural_motion.md).

``generate_sequence(seed, duration_s)`` gives a plausible full-body
:class:`~egopose.skeleton.types.Motion` (standing, walking, running, sitting, squatting, kneeling,
picking up, reaching, waving, pointing, looking around) for a randomised adult subject;
``generate_dataset(n, seed)`` gives many subjects.

Resampling any motion in time (:func:`resample_motion`) and reading mocap files (BVH, ASF/AMC) at
a target rate (:func:`load_motion`, :func:`load_body_poses`) live here too, above the skeleton
layer's readers.
"""

from egopose.motion.actions import ACTIONS, DURATION_RANGE_S
from egopose.motion.bvh_loading import load_body_poses, load_motion
from egopose.motion.metrics import bone_lengths, foot_slide, joint_accelerations, joint_angles_deg
from egopose.motion.procedural import (
    ActionSpec,
    generate_dataset,
    generate_script,
    generate_sequence,
    subject_for_seed,
)
from egopose.motion.resample import resample_motion
from egopose.motion.skeleton import (
    JOINT_NAMES,
    BodyDims,
    SubjectParams,
    body_dims,
    build_skeleton,
    sample_subject,
)

__all__ = [
    "ACTIONS",
    "DURATION_RANGE_S",
    "JOINT_NAMES",
    "ActionSpec",
    "BodyDims",
    "SubjectParams",
    "body_dims",
    "bone_lengths",
    "build_skeleton",
    "foot_slide",
    "generate_dataset",
    "generate_script",
    "generate_sequence",
    "joint_accelerations",
    "joint_angles_deg",
    "load_body_poses",
    "load_motion",
    "resample_motion",
    "sample_subject",
    "subject_for_seed",
]
