"""kinehull's built-in stage kinds and variants. They register through the ``kinehull.plugins``
entry point, exactly as a third-party package would."""

from kinehull.hookspec import hookimpl


@hookimpl
def kinehull_register_kinds(register):  # type: ignore[no-untyped-def]
    from kinehull_plugins.kinds import KINDS

    for name, description in KINDS.items():
        register(name, description)


@hookimpl
def kinehull_register_stages(register):  # type: ignore[no-untyped-def]
    from kinehull_plugins.aligner.plugin import SilhouetteLm, TemporalSfsLm
    from kinehull_plugins.csp.plugin import BoundingEdgeCsp, VoxelSurfaceCsp
    from kinehull_plugins.evaluation.articulated_plugin import ArticulatedEvaluator
    from kinehull_plugins.evaluation.body_model_plugin import BodyModelEvaluator
    from kinehull_plugins.evaluation.plugin import RigidSfsEvaluator
    from kinehull_plugins.exporters.capture import EasyMocapCapture
    from kinehull_plugins.exporters.json_files import JointsJson, MotionsJson
    from kinehull_plugins.exporters.meshes import MeshFiles, MeshSequenceFiles
    from kinehull_plugins.exporters.model_files import ModelFiles
    from kinehull_plugins.exporters.ply import CspsPly, HullPly
    from kinehull_plugins.hull.plugin import RefinedVoxelHull, VoxelCarving, VoxelCarvingFrames
    from kinehull_plugins.joints.plugin import RobustSvdJoint, SvdJoint
    from kinehull_plugins.mesh.plugin import MarchingCubes, MarchingCubesFrames
    from kinehull_plugins.model.plugin import FromExercises
    from kinehull_plugins.segmentation.clustering_stage import MotionClustering
    from kinehull_plugins.segmentation.em import Em
    from kinehull_plugins.segmentation.plugin import DominantMotion
    from kinehull_plugins.segmentation.refiner import ScrTcr
    from kinehull_plugins.segmentation.studio_truth import StudioTruthSegmentation
    from kinehull_plugins.silhouette.plugin import BackgroundDifference, ChromaKey, Threshold
    from kinehull_plugins.sources.acquisition import AcquisitionFolder, StudioAcquisition
    from kinehull_plugins.sources.easymocap import EasyMocapSource
    from kinehull_plugins.sources.middlebury_stage import MiddleburySource
    from kinehull_plugins.sources.studio import StudioSource

    for stage in (
        EasyMocapSource,
        StudioSource,
        MiddleburySource,
        BoundingEdgeCsp,
        VoxelSurfaceCsp,
        TemporalSfsLm,
        SilhouetteLm,
        VoxelCarving,
        RefinedVoxelHull,
        RigidSfsEvaluator,
        SvdJoint,
        RobustSvdJoint,
        HullPly,
        CspsPly,
        MotionsJson,
        DominantMotion,
        ScrTcr,
        VoxelCarvingFrames,
        MarchingCubes,
        MarchingCubesFrames,
        MeshFiles,
        MeshSequenceFiles,
        BackgroundDifference,
        ChromaKey,
        Threshold,
        EasyMocapCapture,
        Em,
        ArticulatedEvaluator,
        ModelFiles,
        StudioAcquisition,
        AcquisitionFolder,
        FromExercises,
        StudioTruthSegmentation,
        BodyModelEvaluator,
        JointsJson,
        MotionClustering,
    ):
        register(stage)
    # The tracker (issue 10) and its exporters.
    from kinehull_plugins.evaluation.mocap import MocapEvaluator
    from kinehull_plugins.exporters.mocap_files import PosesBvh, PosesJson, PosesTrc
    from kinehull_plugins.model.from_file import ModelFromFile
    from kinehull_plugins.tracker.plugin import AllAtOnceTracker, HierarchicalTracker

    for stage in (ModelFromFile, HierarchicalTracker, AllAtOnceTracker, MocapEvaluator, PosesJson, PosesBvh, PosesTrc):
        register(stage)
    from kinehull_plugins.evaluation.mocap_views import MocapViews

    register(MocapViews)
    from kinehull_plugins.joints.articulated_stage import ArticulatedLmJoint

    register(ArticulatedLmJoint)


@hookimpl
def kinehull_add_commands(subparsers):  # type: ignore[no-untyped-def]
    from kinehull_plugins.studio.cli import add_studio_commands

    add_studio_commands(subparsers)


@hookimpl(specname="kinehull_add_commands")
def kinehull_add_calib_commands(subparsers):  # type: ignore[no-untyped-def]
    from kinehull_plugins.calib.cli import add_calib_commands

    add_calib_commands(subparsers)
