"""The training-split descriptor stage (vprbench.engine.training_descriptors): the descriptors of
every condition's training frames, as cache files beside the unit's test descriptors; a complete
file is read, a damaged one recomputed; the test split is never read."""
from __future__ import annotations

import numpy as np
import pytest
from test_runner import make_route

import vprbench
from vprbench.engine.describing import descriptor_dir
from vprbench.engine.training_descriptors import sample_frames, training_descriptors
from vprbench.errors import DatasetError


@pytest.fixture
def route_ds(tmp_path):
    root = make_route(tmp_path / "route", n=60)
    return vprbench.get_dataset(str(root), test_frames=20, train_frames=40)


def never_test(ds, monkeypatch):
    """Make any read of the test split fail the test."""
    frames, names = ds.frames, ds.image_names

    def guard_frames(c, split, *a, **k):
        assert split != "test", "the training stage read test frames"
        return frames(c, split, *a, **k)

    def guard_names(c, split):
        assert split != "test", "the training stage read test names"
        return names(c, split)

    monkeypatch.setattr(ds, "frames", guard_frames)
    monkeypatch.setattr(ds, "image_names", guard_names)


def test_every_training_frame_of_every_condition_once(route_ds, monkeypatch):
    method = vprbench.create_method("seqslam-sad")
    expected = {c: method.describe(route_ds.frames(c, "train", method.input_size, method.color).copy())
                for c in route_ds.conditions}
    never_test(route_ds, monkeypatch)
    out = training_descriptors(method, route_ds)
    assert list(out.descriptors) == route_ds.conditions == ["dawn", "dusk", "noon"]
    for c in route_ds.conditions:
        assert out.descriptors[c].shape == (40, expected[c].shape[1]) and out.descriptors[c].dtype == np.float32
        np.testing.assert_array_equal(out.descriptors[c], expected[c])
        np.testing.assert_array_equal(out.places[c], np.arange(40))
        assert out.files[c] == descriptor_dir(method, route_ds) / "train" / f"{c}.npy"
    assert out.from_cache == []
    X, labels, places = out.stacked()
    assert X.shape == (120, expected["dawn"].shape[1]) and labels.tolist() == [0] * 40 + [1] * 40 + [2] * 40
    assert places.tolist() == list(range(40)) * 3


def test_a_complete_file_is_read_and_a_damaged_one_recomputed(route_ds):
    method = vprbench.create_method("seqslam-sad")
    first = training_descriptors(method, route_ds)
    calls = []
    describe = method.describe
    method.describe = lambda frames: calls.append(len(frames)) or describe(frames)
    again = training_descriptors(method, route_ds)
    assert calls == [] and again.from_cache == ["dawn", "dusk", "noon"]
    first.files["noon"].write_bytes(b"not an array")
    third = training_descriptors(method, route_ds)
    assert calls == [40] and third.from_cache == ["dawn", "dusk"]
    np.testing.assert_array_equal(third.descriptors["noon"], first.descriptors["noon"])


def test_a_sample_is_evenly_spaced_rows_of_the_whole_split_in_its_own_files(route_ds, monkeypatch):
    method = vprbench.create_method("seqslam-sad")
    whole = training_descriptors(method, route_ds)
    route_ds._memory.clear()  # the sample decodes only its frames: the same bytes
    part = training_descriptors(method, route_ds, max_frames=7)
    local = sample_frames(40, 7)
    assert local.tolist() == [0, 6, 13, 20, 26, 32, 39]
    for c in route_ds.conditions:
        np.testing.assert_array_equal(part.descriptors[c], whole.descriptors[c][local])
        np.testing.assert_array_equal(part.frames[c], local)
        assert part.files[c].parent.name == "train-sample7"


def test_frames_at_are_the_split_rows_without_decoding_the_split(route_ds):
    local = np.array([3, 17, 39])
    sub = route_ds.frames_at("dusk", "train", local, (32, 16), "gray")
    assert not route_ds._memory  # nothing but these three frames was decoded
    full = route_ds.frames("dusk", "train", (32, 16), "gray")
    np.testing.assert_array_equal(sub, full[local])
    assert sub.flags.writeable


def test_a_dataset_without_training_frames_is_one_line(tmp_path):
    ds = vprbench.get_dataset(str(make_route(tmp_path / "r", n=20)))
    with pytest.raises(DatasetError, match="has no training frames"):
        training_descriptors(vprbench.create_method("seqslam-sad"), ds)
