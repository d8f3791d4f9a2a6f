"""granular.study.job_path: the workflow's jobs run the granular beside Snakemake's Python
(the end-to-end check, from a PATH without it, is tests/workflow's tiny study)."""

import os

from granular.study.job_path import interpreter_first


def _bin(tmp_path, with_script=True):
    d = tmp_path / "venv" / "bin"
    d.mkdir(parents=True)
    if with_script:
        (d / "granular").write_text("#!/bin/sh\n")
    return d


def test_the_interpreters_directory_goes_first_once(tmp_path):
    d = _bin(tmp_path)
    env = {"PATH": os.pathsep.join(["/usr/bin", "/bin"])}
    assert interpreter_first(env, str(d / "python3"))
    assert env["PATH"].split(os.pathsep) == [str(d), "/usr/bin", "/bin"]
    assert not interpreter_first(env, str(d / "python3"))  # already first: unchanged
    assert env["PATH"].split(os.pathsep) == [str(d), "/usr/bin", "/bin"]


def test_an_empty_or_missing_path_gets_the_directory_alone(tmp_path):
    d = _bin(tmp_path)
    for env in ({}, {"PATH": ""}):
        assert interpreter_first(env, str(d / "python3"))
        assert env["PATH"] == str(d)


def test_nothing_changes_where_no_granular_lies_beside_the_interpreter(tmp_path):
    d = _bin(tmp_path, with_script=False)
    env = {"PATH": "/usr/bin"}
    assert not interpreter_first(env, str(d / "python3"))
    assert env == {"PATH": "/usr/bin"}
