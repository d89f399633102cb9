"""Part of a recording: --sequence, --n-scans, --jump, with the reader protocol kept."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from _synthetic import expected_pose_labels, write_kitti_sequence
from lidarodom.sources import SourceError, open_source
from lidarodom.sources.selection import SelectedSequence, Selection, select_sequences

SPEED, YAW_RATE, DT = 10.0, 0.2, 0.1


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec")
    write_kitti_sequence(root, "00", n=10, dt=DT, speed=SPEED, yaw_rate=YAW_RATE)
    write_kitti_sequence(root, "01", n=8, dt=DT, speed=SPEED, yaw_rate=YAW_RATE)
    return root


def test_n_scans_after_a_jump_are_those_scans_with_their_own_frame_numbers(recording):
    whole = open_source(recording)[0]
    (part,) = select_sequences(open_source(recording), Selection(sequence="00", n_scans=5, jump=2))
    assert isinstance(part, SelectedSequence) and len(part) == 5 and part.name == "00"
    assert part.frame_numbers.tolist() == [2, 3, 4, 5, 6]
    np.testing.assert_array_equal(part.times, whole.times[2:7])
    np.testing.assert_array_equal(part.read_points(0), whole.read_points(2))
    np.testing.assert_array_equal(part[-1].points, whole.read_points(6))
    assert part[0].frame == 2 and part.describe(0) == whole.describe(2) and part.frame_path(4) == whole.frame_path(6)
    with pytest.raises(IndexError, match="5 selected frames"):
        part.read_points(5)


def test_the_labels_of_a_part_are_those_of_its_transitions(recording):
    (part,) = select_sequences(open_source(recording), Selection(sequence="00", n_scans=4, jump=3))
    labels = part.labels(np.arange(4))
    speed, yaw_rate = expected_pose_labels(DT, SPEED, YAW_RATE)
    assert labels.source == "poses" and len(labels.speed) == 3
    np.testing.assert_allclose(labels.speed, speed, rtol=1e-6)
    np.testing.assert_allclose(labels.yaw_rate, yaw_rate, rtol=1e-6)


def test_what_the_reader_offers_reads_through(recording):
    whole = open_source(recording)[1]
    (part,) = select_sequences(open_source(recording), Selection(sequence="01", jump=1))
    assert (part.path, part.format, part.sensor, part.role, part.truth) == (
        whole.path,
        whole.format,
        whole.sensor,
        whole.role,
        whole.truth,
    )
    assert part.times_file == whole.times_file and part.label_mode == "poses"  # the KITTI reader's own
    assert part.skipped == {} and part.tags() == whole.tags() and part.fingerprint() == whole.fingerprint()
    assert part.key_options() != whole.key_options()  # a part is stored apart from the whole
    again = pickle.loads(pickle.dumps(part))  # a process pool can share it
    assert len(again) == 7 and np.array_equal(again.read_points(0), whole.read_points(1))


def test_a_sequence_is_chosen_by_name_or_by_index(recording):
    assert [s.name for s in select_sequences(open_source(recording), Selection(sequence="01"))] == ["01"]
    assert [s.name for s in select_sequences(open_source(recording), Selection(sequence=0))] == ["00"]
    assert [s.name for s in select_sequences(open_source(recording), Selection(sequence="-1"))] == ["01"]
    assert len(select_sequences(open_source(recording), Selection(n_scans=3))) == 2  # each sequence cut
    assert all(len(s) == 3 for s in select_sequences(open_source(recording), Selection(n_scans=3)))


def test_an_unknown_sequence_lists_the_names_there_are(recording):
    with pytest.raises(SourceError, match=r"rec.*no sequence '07'; the sequences are 00, 01"):
        select_sequences(open_source(recording), Selection(sequence="07"), where=str(recording))


def test_a_jump_past_the_end_names_the_sequence_and_its_length(recording):
    with pytest.raises(SourceError, match=r"sequence 01: jump 8 skips past the end: it has 8 scan\(s\)"):
        select_sequences(open_source(recording), Selection(jump=8))
    (tail,) = select_sequences(open_source(recording), Selection(sequence="01", n_scans=50, jump=6))
    assert tail.frame_numbers.tolist() == [6, 7]  # more scans asked than there are: what there is


@pytest.mark.parametrize("kwargs", [{"n_scans": 0}, {"n_scans": -3}, {"jump": -1}, {"n_scans": 2.5}])
def test_a_count_that_is_not_a_whole_number_in_range_is_refused(kwargs):
    with pytest.raises((ValueError, TypeError), match="n_scans|jump|integer"):
        Selection(**kwargs)


def test_everything_is_the_list_as_it_is(recording):
    sequences = open_source(recording)
    assert select_sequences(sequences, Selection()) == sequences and select_sequences(sequences, None) == sequences


class _Stream:
    """A streaming reader: items in order, no length."""

    name = "live"
    sensor = "VLP-16"

    def __iter__(self):
        return iter(range(100, 120))


def test_a_streaming_reader_yields_the_selected_items():
    (part,) = select_sequences([_Stream()], Selection(n_scans=3, jump=4))
    assert list(part) == [104, 105, 106] and part.sensor == "VLP-16"
    assert not hasattr(part, "__len__")


def test_a_store_built_from_a_part_holds_exactly_its_scans(recording, tmp_path):
    from lidarodom.data.build import build_store
    from lidarodom.data.store import open_store

    build_store(select_sequences(open_source(recording), Selection(sequence="00", n_scans=5, jump=2)), tmp_path / "s")
    (stored,) = open_store(tmp_path / "s").sequences
    assert stored.frames.tolist() == [2, 3, 4, 5, 6]
    speed, _ = expected_pose_labels(DT, SPEED, YAW_RATE)
    assert np.isnan(stored.labels[0]).all()  # the first kept scan ends no transition of the part
    np.testing.assert_allclose(stored.labels[1:, 0], speed, rtol=1e-6)
