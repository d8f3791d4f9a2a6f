"""granular.atomic: a file appears under its final name only when complete; a failure
replaces nothing and leaves no temporary."""

import os

import numpy as np
import pytest

from granular.atomic import is_temporary, replacing, replacing_all, temporary


def test_temporaries_are_hidden_beside_the_file_and_recognised(tmp_path):
    t = temporary(tmp_path / "run.json")
    assert t.parent == tmp_path and t.name == f".run.json.{os.getpid()}.part"
    k = temporary(tmp_path / "checkpoint.npz", keep_suffix=True)
    assert k.name == f".checkpoint.{os.getpid()}.part.npz" and k.suffix == ".npz"
    assert is_temporary(t) and is_temporary(k)
    for final in ("run.json", "series.parquet", ".parts", "checkpoint.npz", "a.part"):
        assert not is_temporary(tmp_path / final)


def test_the_file_appears_only_after_the_body(tmp_path):
    out = tmp_path / "table.csv"
    with replacing(out) as tmp:
        tmp.write_text("a,b\n")
        assert not out.exists()
    assert out.read_text() == "a,b\n" and os.listdir(tmp_path) == ["table.csv"]


def test_keep_suffix_lets_numpy_pick_the_format(tmp_path):
    out = tmp_path / "checkpoint.npz"
    with replacing(out, keep_suffix=True) as tmp:
        np.savez(tmp, x=np.arange(3))  # would append .npz to a name without it
    assert np.load(out)["x"].tolist() == [0, 1, 2] and os.listdir(tmp_path) == [out.name]


def test_a_failure_in_the_body_keeps_the_old_file_and_no_temporary(tmp_path):
    out = tmp_path / "observables.json"
    out.write_text("old")
    with pytest.raises(RuntimeError), replacing(out) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk full")
    assert out.read_text() == "old" and os.listdir(tmp_path) == [out.name]


def test_several_files_appear_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    with pytest.raises(OSError), replacing_all([a, b]) as (ta, tb):
        ta.write_text("A")
        raise OSError(28, "No space left on device")  # while writing the second
    assert os.listdir(tmp_path) == []
    with replacing_all([a, b]) as (ta, tb):
        ta.write_text("A")
        tb.write_text("B")
    assert a.read_text() == "A" and b.read_text() == "B"
    assert sorted(os.listdir(tmp_path)) == ["a.json", "b.json"]


def test_a_failed_rename_names_the_final_file_and_leaves_no_temporary(tmp_path):
    blocked = tmp_path / "out.json"
    blocked.mkdir()
    (blocked / "x").write_text("a directory in the way")
    with pytest.raises(OSError) as err, replacing(blocked) as tmp:
        tmp.write_text("{}")
    assert err.value.filename == str(blocked)
    assert not [f for f in tmp_path.iterdir() if is_temporary(f)]
