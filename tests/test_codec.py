import numpy as np
import pytest
from toy_plugins import SphereFrames, sphere_rig

from kinehull.artifacts import CameraRig, MultiViewSequence, VoxelHull
from kinehull.artifacts.codec import CodecError, decode, encode


def test_record_roundtrip_keeps_dtype_shape_and_bits():
    rng = np.random.default_rng(0)
    arrays = {
        "f8": rng.normal(size=(5, 3)),
        "f4": rng.normal(size=(7,)).astype(np.float32),
        "u1": rng.integers(0, 255, size=(4, 4, 3), dtype=np.uint8),
        "b": rng.random((3, 5)) > 0.5,
        "i2": np.array([-3, 4], dtype=">i2"),
        "empty": np.zeros((0, 3)),
        "scalar": np.array(3.5),
    }
    meta, back = decode(encode({"k": [1, "x"]}, arrays))
    assert meta == {"k": [1, "x"]}
    for name, arr in arrays.items():
        assert back[name].dtype == arr.dtype and back[name].shape == arr.shape
        assert np.array_equal(back[name], arr)
    assert np.isnan(decode(encode({}, {"n": np.array([np.nan])}))[1]["n"][0])


def test_object_arrays_are_refused_both_ways():
    with pytest.raises(CodecError, match="object dtype"):
        encode({}, {"o": np.array([object()], dtype=object)})
    blob = bytearray(encode({}, {"x": np.zeros(2)}))
    blob = blob.replace(b'"<f8"', b'"|O8"')
    with pytest.raises(CodecError):
        decode(bytes(blob))
    with pytest.raises(CodecError, match="magic"):
        decode(b"PK\x03\x04 not ours")


def test_artifacts_roundtrip_bit_for_bit():
    rig = sphere_rig(3)
    seq = MultiViewSequence(rig, ["a", "b"], SphereFrames(rig))
    back = MultiViewSequence.from_records(list(seq.to_records()))
    assert back.same_as(seq)
    assert back.frame_names == ["a", "b"]
    assert all(c1.equals(c2) for c1, c2 in zip(back.rig.cameras, rig.cameras))
    occ = np.random.default_rng(1).random((5, 6, 7)) > 0.5
    hull = VoxelHull(occ, np.array([0.1, 0.2, 0.3]), 0.01)
    assert VoxelHull.from_records(list(hull.to_records())).same_as(hull)
    assert not VoxelHull(~occ, hull.origin, 0.01).same_as(hull)
    assert CameraRig.from_records(list(rig.to_records())).same_as(rig)


def test_sequence_rejects_views_that_do_not_match_the_rig():
    rig = sphere_rig(2)

    def bad_loader(k):
        views = SphereFrames(rig)(k)
        return type(views)(views.images, (views.masks[0][:10], views.masks[1]))

    seq = MultiViewSequence(rig, ["f0"], bad_loader)
    with pytest.raises(ValueError, match="frame 'f0', camera '00': mask"):
        seq.frame(0)
