"""Files are written whole or not at all, files and folders alike."""

import pytest

from twin.files import write_text_atomically, written_atomically


def test_a_completed_write_replaces_the_target(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text("old")
    write_text_atomically(target, "new")
    assert target.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_a_failed_write_leaves_the_old_file_and_no_partial(tmp_path):
    target = tmp_path / "bus.blf"
    target.write_text("old")
    with pytest.raises(RuntimeError), written_atomically(target) as partial:
        assert partial.suffix == ".blf"  # writers that choose their format by the suffix
        partial.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["bus.blf"]


def test_a_folder_is_replaced_whole_and_readable(tmp_path):
    target = tmp_path / "step-0000100"
    target.mkdir()
    (target / "stale.safetensors").write_text("old")
    with written_atomically(target) as partial:
        partial.mkdir()
        (partial / "agent.safetensors").write_text("new")
    assert [p.name for p in target.iterdir()] == ["agent.safetensors"]
    assert (target / "agent.safetensors").stat().st_mode & 0o777 == 0o644


def test_a_partial_left_by_a_killed_writer_is_cleared(tmp_path):
    target = tmp_path / "train.rrd"
    (tmp_path / ".train.partial.rrd").write_text("left over")
    write_text_atomically(target, "whole")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train.rrd"]
