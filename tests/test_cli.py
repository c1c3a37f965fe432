"""The command line's shared options: --data before or after the command's name."""
from __future__ import annotations

import json

import pytest

from app.cli import main


def test_data_before_or_after_the_command_names_the_same_store(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DOORQUAL_DATA", raising=False)
    data = str(tmp_path / "data")
    assert main(["--data", data, "env", "create", "lab"]) == 0
    capsys.readouterr()
    assert main(["env", "list", "--data", data, "--json"]) == 0
    after = json.loads(capsys.readouterr().out)
    assert main(["--data", data, "env", "list", "--json"]) == 0
    before = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in after["environments"]] == [e["name"] for e in before["environments"]] == ["lab"]
    monkeypatch.setenv("DOORQUAL_DATA", data)
    assert main(["env", "list", "--json"]) == 0
    assert [e["name"] for e in json.loads(capsys.readouterr().out)["environments"]] == ["lab"]


def test_data_given_twice_differently_is_one_line_and_exit_2(tmp_path, capsys):

    with pytest.raises(SystemExit) as stop:
        main(["--data", str(tmp_path / "a"), "env", "list", "--data", str(tmp_path / "b")])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--data is given twice" in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
