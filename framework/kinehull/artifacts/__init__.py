"""Artifact types: the typed data that flows between stages."""

from kinehull.artifacts.acquisition import Acquisition, Capture
from kinehull.artifacts.base import ARTIFACT_TYPES, Artifact, artifact_type
from kinehull.artifacts.body_model import BodyModel, ModelFileError, read_model, write_model
from kinehull.artifacts.codec import Record
from kinehull.artifacts.generic import ArrayBundle, GroundTruth, Metrics
from kinehull.artifacts.hull import VoxelHull, VoxelHulls
from kinehull.artifacts.joints import Joint, Joints
from kinehull.artifacts.mesh import Mesh, MeshSequence
from kinehull.artifacts.motion import RigidMotions
from kinehull.artifacts.points import SurfacePoints
from kinehull.artifacts.pose_overlay import PoseOverlay
from kinehull.artifacts.poses import Poses
from kinehull.artifacts.rig import CameraRig
from kinehull.artifacts.segmentation import Segmentation
from kinehull.artifacts.sequence import FileFrames, FrameViews, InMemoryFrames, MultiViewSequence
from kinehull.artifacts.view_files import SourceFileError, ViewFiles, easymocap_files

__all__ = [
    "Acquisition",
    "ARTIFACT_TYPES",
    "ArrayBundle",
    "Artifact",
    "BodyModel",
    "CameraRig",
    "Capture",
    "FileFrames",
    "FrameViews",
    "GroundTruth",
    "InMemoryFrames",
    "Joint",
    "Joints",
    "Metrics",
    "ModelFileError",
    "MultiViewSequence",
    "PoseOverlay",
    "Poses",
    "Record",
    "RigidMotions",
    "Segmentation",
    "SourceFileError",
    "SurfacePoints",
    "ViewFiles",
    "VoxelHull",
    "VoxelHulls",
    "Mesh",
    "MeshSequence",
    "artifact_type",
    "easymocap_files",
    "read_model",
    "write_model",
]
