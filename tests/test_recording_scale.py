"""Recording that grows with the work, not with the capture: frames streamed through the MCAP and
the .rrd, a sequence read from files recorded by reference (checked on replay), bounded viewer
images, and files that are no recording at all."""

from __future__ import annotations

import pickle
import sys
import weakref
from pathlib import Path

import cv2
import numpy as np
import pytest
import toy_plugins
from pydantic import Field
from toy_plugins import SphereFrames, sphere_rig

from kinehull.artifacts import FrameViews, MultiViewSequence, SourceFileError, easymocap_files
from kinehull.artifacts import sequence as sequence_module
from kinehull.artifacts.codec import decode_meta
from kinehull.hookspec import hookimpl
from kinehull.io.easymocap import read_view, write_calibration, write_view
from kinehull.pipeline import build_pipeline
from kinehull.recording import mcap_index
from kinehull.recording.mcap_store import McapRecorder, NotARecordingError, read_run
from kinehull.recording.rrd_convert import mcap_to_rrd
from kinehull.registry import load_registry
from kinehull.review import ReviewError, replay
from kinehull.runner import run_pipeline
from kinehull.stage import Context, Params, Port, Stage


class FilesParams(Params):
    path: Path = Field(description="EasyMocap capture")
    embed: bool = False


class FileSource(Stage):
    """A capture on disk as a sequence recorded by reference to its files (or embedded)."""

    kind = "source"
    name = "test-files"
    Params = FilesParams
    outputs = {"sequence": Port(MultiViewSequence)}

    def run(self, ctx: Context) -> dict:
        p: FilesParams = self.params  # type: ignore[assignment]
        rig, frames = sphere_rig(3), ["000000", "000001", "000002"]
        files = easymocap_files(p.path, rig.names, frames, embed=p.embed)
        return {"sequence": MultiViewSequence.from_files(rig, frames, files)}


@hookimpl(specname="kinehull_register_stages")
def register_file_source(register):  # type: ignore[no-untyped-def]
    register(FileSource)


@pytest.fixture(scope="module")
def files_registry():
    return load_registry((toy_plugins, sys.modules[__name__]))


def write_capture(root: Path, frames: int = 3, image_ext: str = ".png") -> MultiViewSequence:
    rig = sphere_rig(3)
    write_calibration(root, list(rig.cameras))
    seq = MultiViewSequence(rig, [f"{k:06d}" for k in range(frames)], SphereFrames(rig))
    for k in range(frames):
        v = seq.frame(k)
        for cam, img, mask in zip(rig.cameras, v.images, v.masks):
            write_view(root, cam.name, f"{k:06d}", img, mask, image_ext)
    return seq


class CountingFrames:
    """SphereFrames that counts how many frames are alive at once (loaded, not yet freed)."""

    def __init__(self, rig):  # type: ignore[no-untyped-def]
        self.frames = SphereFrames(rig)
        self.alive = self.most = self.loads = 0

    def _freed(self) -> None:
        self.alive -= 1

    def __call__(self, k: int) -> FrameViews:
        views = self.frames(k)
        self.alive += 1
        self.loads += 1
        self.most = max(self.most, self.alive)
        weakref.finalize(views.images[0], self._freed)
        return views


def record_node(path: Path, seq: MultiViewSequence) -> None:
    mcap = McapRecorder(path, {"run_id": "x"})
    mcap.write_artifact("src", "sequence", seq)
    mcap.write_node("src", {"kind": "source", "plugin": "t", "status": "ok", "outputs": {"sequence": "s"}})
    mcap.close("ok")


def record_parts(rec, topic: str) -> list[str]:  # type: ignore[no-untyped-def]
    return [decode_meta(p).get("part") for p in rec.payloads(topic)]


def test_recording_and_reading_a_sequence_holds_one_frame_at_a_time(tmp_path, monkeypatch):
    rig = sphere_rig(3)
    loader = CountingFrames(rig)
    seq = MultiViewSequence(rig, [f"{k}" for k in range(12)], loader)
    record_node(tmp_path / "run.mcap", seq)
    assert loader.loads == 12 and loader.most <= 2 and not seq._cache  # streamed, and the cache untouched

    reads: list[int] = []
    record = mcap_index.McapFile.record
    monkeypatch.setattr(mcap_index.McapFile, "record", lambda self, ref: reads.append(1) or record(self, ref))
    rec = read_run(tmp_path / "run.mcap")
    assert not reads  # reading the run decodes no message
    back = rec.output("src", "sequence")
    assert len(reads) == 1  # the rig's record; views are read when their frame is
    back.frame(5)
    assert len(reads) == 1 + len(rig)
    assert back.same_as(seq) and loader.most <= 2
    shipped = pickle.loads(pickle.dumps(back._loader))  # as a process executor sends it
    assert np.array_equal(shipped(3).images[1], seq.frame(3).images[1])
    mcap_to_rrd(tmp_path / "run.mcap", tmp_path / "run.rrd")  # the .rrd from it reads frame by frame too
    assert (tmp_path / "run.rrd").stat().st_size > 0 and loader.most <= 2


def test_a_sequence_from_files_is_recorded_by_reference_and_checked_on_replay(files_registry, tmp_path):
    original = write_capture(tmp_path / "cap")
    raw = {
        "nodes": {
            "src": {"kind": "source", "plugin": "test-files", "params": {"path": str(tmp_path / "cap")}},
            "hull": {
                "kind": "hull",
                "plugin": "voxel-carving",
                "inputs": {"sequence": "src.sequence"},
                "params": {"resolution": 12},
            },
        }
    }
    run_pipeline(build_pipeline(raw, files_registry), tmp_path / "run", files_registry, log=lambda s: None)
    rec = read_run(tmp_path / "run" / "run.mcap")
    parts = record_parts(rec, "/src/sequence")
    assert parts.count("files") == 3 and "view" not in parts
    assert (tmp_path / "run" / "run.mcap").stat().st_size < 3 * 3 * 80 * 60 * 3  # less than the pixels
    back = rec.output("src", "sequence")
    assert isinstance(back, MultiViewSequence) and back.same_as(original)

    replay(tmp_path / "run", "hull", tmp_path / "again", files_registry)
    again = read_run(tmp_path / "again" / "run.mcap")
    assert again.payloads("/src/sequence") == rec.payloads("/src/sequence")
    assert again.payloads("/hull/hull") == rec.payloads("/hull/hull")

    changed = tmp_path / "cap" / "images" / "01" / "000002.png"
    img = cv2.imread(str(changed))
    img[10, 10] ^= 255
    cv2.imwrite(str(changed), img)
    with pytest.raises(ReviewError, match=rf"src.sequence was recorded by reference, and {changed}: "):
        replay(tmp_path / "run", "hull", tmp_path / "r2", files_registry)
    with pytest.raises(SourceFileError, match=f"{changed}: changed since it was recorded"):
        back.frame(2)
    back.frame(1)  # the unchanged frames still load
    gone = tmp_path / "cap" / "masks" / "00" / "000000.png"
    gone.unlink()
    with pytest.raises(ReviewError, match=f"{gone}: missing"):
        replay(tmp_path / "run", "hull", tmp_path / "r3", files_registry)


def test_asked_to_embed_a_sequence_from_files_records_its_pixels(files_registry, tmp_path):
    original = write_capture(tmp_path / "cap", frames=3)
    raw = {"nodes": {"src": {"kind": "source", "plugin": "test-files", "params": {"path": str(tmp_path / "cap")}}}}
    raw["nodes"]["src"]["params"]["embed"] = True
    run_pipeline(build_pipeline(raw, files_registry), tmp_path / "run", files_registry, log=lambda s: None)
    rec = read_run(tmp_path / "run" / "run.mcap")
    back = rec.output("src", "sequence")
    assert isinstance(back, MultiViewSequence) and back.files is None and back.same_as(original)
    assert record_parts(rec, "/src/sequence").count("view") == 3 * 3  # the pixels are in it


@pytest.mark.parametrize("ext", [".png", ".jpg"])
def test_file_frames_decode_exactly_as_the_easymocap_reader(tmp_path, ext):
    seq = write_capture(tmp_path / "cap", frames=1, image_ext=ext)
    files = MultiViewSequence.from_files(
        seq.rig, seq.frame_names, easymocap_files(tmp_path / "cap", seq.rig.names, ["000000"])
    )
    views = files.frame(0)
    for c, cam in enumerate(seq.rig.cameras):
        img, mask = read_view(tmp_path / "cap", cam, "000000")
        assert np.array_equal(views.images[c], img) and np.array_equal(views.masks[c], mask)


def test_the_viewer_gets_images_of_at_most_640_pixels_with_matching_pinholes(tmp_path, monkeypatch):
    import rerun as rr
    import rerun.chunk

    rig = sphere_rig(2, width=1300, height=700)
    frames = [
        FrameViews(
            tuple(np.full((700, 1300, 3), 90 + c, np.uint8) for c in range(2)), (np.eye(700, 1300, dtype=bool),) * 2
        )
    ]
    seq = MultiViewSequence(rig, ["0"], sequence_module.InMemoryFrames(tuple(frames)))
    sizes: list[tuple[int, ...]] = []
    jpeg = sequence_module._jpeg
    monkeypatch.setattr(sequence_module, "_jpeg", lambda img: sizes.append(img.shape) or jpeg(img))
    rec = rr.RecordingStream("test")
    rec.save(str(tmp_path / "v.rrd"))
    seq.log_rerun(rec, "seq")
    rec.flush()
    rec.disconnect()
    assert sequence_module.preview_size(1300, 700) == (4, (325, 175))
    assert sizes == [(175, 325, 3)] * 2
    table = rerun.chunk.RrdReader(str(tmp_path / "v.rrd")).stream().collect()
    assert "Pinhole:resolution" in table.summary()

    # A 1624x1224 JPEG on disk is decoded straight to a quarter of its size.
    big = sphere_rig(1, width=1624, height=1224)
    write_calibration(tmp_path / "big", list(big.cameras))
    silhouette = np.zeros((1224, 1624), bool)
    silhouette[200:1000, 400:1200] = True
    write_view(tmp_path / "big", "00", "000000", np.zeros((1224, 1624, 3), np.uint8), silhouette, ".jpg")
    files = easymocap_files(tmp_path / "big", ["00"], ["000000"])
    ((img, mask),) = MultiViewSequence.from_files(big, ["000000"], files).previews(0)
    assert img.shape == (306, 406, 3) and mask.shape == (306, 406)
    assert mask[50:250, 100:300].all() and not mask[:40].any()


@pytest.mark.parametrize(
    "content", [b"", b"\x00garbage, not an MCAP file" * 10, mcap_index.MAGIC + bytes(range(256)) * 4]
)
def test_a_file_that_is_no_recording_is_named_and_no_rrd_is_written(tmp_path, content):
    path = tmp_path / "run.mcap"
    path.write_bytes(content)
    with pytest.raises(NotARecordingError, match=f"{path}: not a kinehull recording"):
        read_run(path)
    with pytest.raises(NotARecordingError, match="not a kinehull recording"):
        mcap_to_rrd(path, tmp_path / "run.rrd")
    assert not (tmp_path / "run.rrd").exists()
    with pytest.raises(ReviewError, match="not a kinehull recording"):
        replay(tmp_path, "hull", tmp_path / "out", load_registry())


def test_an_mcap_file_of_another_program_is_no_kinehull_recording(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="someone")
        writer.finish()
    with pytest.raises(NotARecordingError, match="profile 'ros2'"):
        read_run(path)
