"""Worker settings: stored in the data directory, checked, changed through `doorqual jobs settings`."""
from __future__ import annotations

import json

import pytest

from app.cli import main
from app.errors import UsageError
from app.worker.settings import WorkerSettings


def test_settings_round_trip_through_the_store(store):
    assert WorkerSettings.load(store) == WorkerSettings()
    WorkerSettings(debounce_s=5, qualified_recipe={"epochs": 3}).save(store)
    assert WorkerSettings.load(store).qualified_recipe == {"epochs": 3}
    assert WorkerSettings.load(store).debounce_s == 5


@pytest.mark.parametrize("bad, reason", [
    ({"poll_s": "soon"}, "poll_s must be int or float"),
    ({"prelabel": 1}, "prelabel must be bool"),
    ({"debounce_s": -1}, "must be 0 or more"),
    ({"heartbeat_s": 0}, "heartbeat_s must be more than 0"),
    ({"assist_first": 0}, "assist_first must be more than 0"),
    ({"assist_growth": 1.0}, "assist_growth must be more than 1"),
    ({"assist": "yes"}, "assist must be bool"),
    ({"threads": 2}, "unknown worker settings ['threads']"),
])
def test_bad_settings_are_refused_with_the_reason(bad, reason):
    with pytest.raises(UsageError) as error:
        WorkerSettings.from_dict(bad)
    assert reason in str(error.value)


def test_the_settings_command(store, capsys):
    data = str(store.data_dir)
    assert main(["jobs", "settings", "--data", data, "--set", "debounce_s=10",
                 "--set", 'qualified_recipe={"epochs": 20}', "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["debounce_s"], shown["qualified_recipe"]) == (10, {"epochs": 20})
    for bad, reason in ((["--set", "nonsense"], "KEY=VALUE"),
                        (["--set", 'qualified_recipe={"epoch": 2}'], "unknown recipe fields ['epoch']"),
                        (["--set", "poll_s=fast"], "poll_s must be int or float")):
        assert main(["jobs", "settings", "--data", data, *bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and reason in err
    assert WorkerSettings.load(store).qualified_recipe == {"epochs": 20}  # nothing half-changed
