"""A job's outputs as one set (addon.outputs.StagedOutputs): staged beside the output
folder, moved in whole, never mixed with the last run's, nothing of the user's lost."""

from __future__ import annotations

import os

from addon.outputs import SET_NAMES, StagedOutputs


def _write(folder, **files):
    for name, text in files.items():
        (folder / name).write_text(text)


def _listing(folder):
    return {p.name: p.read_text() for p in folder.iterdir()}


def test_a_new_folder_is_the_staging_folder_renamed(tmp_path):
    out = tmp_path / "a" / "job"
    st = StagedOutputs(str(out))
    assert os.path.dirname(st.path) == str(tmp_path / "a") and not out.exists()
    _write(type(out)(st.path), **{"report.json": "new", "model.glb": "g"})
    assert st.final({"x": [os.path.join(st.path, "model.glb"), "other"]}) == \
        {"x": [str(out / "model.glb"), "other"]}
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "model.glb": "g"}
    assert sorted(os.listdir(tmp_path / "a")) == ["job"]


def test_an_old_set_is_replaced_whole(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", "viewer.html": "old", "temperature.exr": "old"})
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "new", "temperature.exr": "new"})
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "temperature.exr": "new"}
    assert sorted(os.listdir(tmp_path)) == ["job"]


def test_the_users_own_files_stay(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old", "viewer.html": "old", "notes.txt": "mine"})
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "new"})
    st.commit()
    st.discard()
    assert _listing(out) == {"report.json": "new", "notes.txt": "mine"}


def test_a_discarded_set_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "job"
    out.mkdir()
    _write(out, **{"report.json": "old"})
    st = StagedOutputs(str(out))
    _write(type(out)(st.path), **{"report.json": "half"})
    st.discard()
    assert _listing(out) == {"report.json": "old"}
    assert sorted(os.listdir(tmp_path)) == ["job"]
    assert "report.json" in SET_NAMES and "notes.txt" not in SET_NAMES
