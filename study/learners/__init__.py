"""The learners: one protocol (:mod:`study.learners.base`), PoWER behind it (:mod:`.power`, its
batch form :mod:`.power_batch`), and the registry a study chooses from (:mod:`.registry`,
``[learner] kind``)."""

from study.learners.base import (
    BatchLearners,
    FloatArray,
    Learner,
    LearnerList,
    LearnerSetup,
    Rating,
    Ratings,
    ThrowModel,
)
from study.learners.registry import (
    DEFAULT_KIND,
    LEARNERS,
    LearnerKind,
    build_batch,
    build_learner,
    learner_from_json,
    learner_kind,
    register,
    unregister,
)

__all__ = [
    "DEFAULT_KIND",
    "LEARNERS",
    "BatchLearners",
    "FloatArray",
    "Learner",
    "LearnerKind",
    "LearnerList",
    "LearnerSetup",
    "Rating",
    "Ratings",
    "ThrowModel",
    "build_batch",
    "build_learner",
    "learner_from_json",
    "learner_kind",
    "register",
    "unregister",
]
