"""vfdrake/errors.py: the output-folder check and the millimetre hint."""
import os

import pytest

from vfdrake.errors import BadInputError, check_output_dir, millimetre_hint


def test_the_write_test_follows_no_symbolic_link(tmp_path):
    """A link planted under the old fixed name of the write test (``.vfdrake_write_test_<pid>``)
    pointing at another file: the check must neither truncate that file nor leave files behind."""
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    os.symlink(victim, out / f".vfdrake_write_test_{os.getpid()}")
    assert check_output_dir(out) == out
    assert victim.read_text() == "precious", "the write test wrote through a symbolic link"
    assert sorted(p.name for p in out.iterdir()) == [f".vfdrake_write_test_{os.getpid()}"]


def test_the_output_folder_is_created_and_a_file_is_refused(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b").is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(BadInputError, match="--out .*file: exists and is not a folder"):
        check_output_dir(tmp_path / "file")


def test_a_read_only_output_folder_is_named(tmp_path, monkeypatch):
    """The folder refuses the write test (the OS's EACCES, as a read-only folder gives a normal
    user; simulated, since root writes into any folder): one line naming the folder."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(BadInputError, match=r"--out .*ro: the output folder is not writable \(Permission denied\)"):
        check_output_dir(tmp_path / "ro")


def test_millimetre_hint_only_when_the_value_in_metres_would_be_plausible():
    assert "did you give millimetres? 1200 mm is 1.2 m" in millimetre_hint(1200.0, 5.0)
    assert millimetre_hint(3.0, 5.0) == "" and millimetre_hint(1e7, 5.0) == ""
