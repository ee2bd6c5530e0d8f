"""Motion data model and file I/O (skeletons, clips, BVH, ops)."""
from .skeleton import Clip, Skeleton, forward_kinematics  # noqa: F401
