"""The Store's typed queries that the app and the worker use instead of SQL: counts per
environment, known hashes, label fingerprints, pre-label marks, settings; AlreadyExists."""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import pytest

from storage import AlreadyExists, Box, CaptureCount, Store, StoreError, Suggestion
from storage.accounts import Accounts


@pytest.fixture
def other(store):
    return store.create_environment("other-floor", seed=3)


def test_taken_names_raise_already_exists(store, env):
    with pytest.raises(AlreadyExists, match="exists already"):
        store.create_environment(env.name)
    with pytest.raises(AlreadyExists, match="exists already"):
        store.create_environment(f"  {env.name} ")
    accounts = Accounts(store)
    accounts.add_user("ana", "correct horse")
    with pytest.raises(AlreadyExists, match="exists already"):
        accounts.add_user("ana", "another password")
    assert issubclass(AlreadyExists, StoreError)
    with pytest.raises(StoreError) as error:
        store.create_environment("  ")
    assert not isinstance(error.value, AlreadyExists)


def test_capture_count_per_environment(store, env, other, jpeg):
    assert store.capture_count(env.id) == CaptureCount(env.id, 0, 0, 0)
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(5)]
    store.add_capture(other.id, jpeg(seed=99))
    store.save_boxes(caps[0].id, [Box(1, 1, 9, 9, 0)], author="a", base_version=0)
    store.save_boxes(caps[1].id, [], author="a", base_version=0)
    store.skip(caps[2].id, author="a")
    assert store.capture_count(env.id) == CaptureCount(env.id, 5, 2, 1)
    assert store.capture_count(other.id) == CaptureCount(other.id, 1, 0, 0)


def test_box_counts_per_capture(store, env, other, jpeg):
    two, none, _ = (store.add_capture(env.id, jpeg(seed=i)) for i in range(3))
    store.save_boxes(two.id, [Box(1, 1, 9, 9, 0), Box(20, 20, 40, 40, 1)], author="a", base_version=0)
    store.save_boxes(none.id, [], author="a", base_version=0)
    elsewhere = store.add_capture(other.id, jpeg(seed=99))
    store.save_boxes(elsewhere.id, [Box(1, 1, 9, 9, 0)], author="a", base_version=0)
    assert store.box_counts(env.id) == {two.id: 2}
    assert store.box_counts(other.id) == {elsewhere.id: 1}


def test_known_hashes_in_chunks_and_per_environment(store, env, other, jpeg):
    data = [jpeg(seed=i) for i in range(3)]
    for item in data[:2]:
        store.add_capture(env.id, item)
    store.add_capture(other.id, data[2])
    real = [hashlib.sha256(item).hexdigest() for item in data]
    unknown = [f"{n:064x}" for n in range(1200)]  # more than one query's bound parameters
    asked = unknown[:700] + [real[1]] + unknown[700:] + [real[0], real[2], real[0]]
    assert store.known_hashes(env.id, asked) == {real[0], real[1]}
    assert store.known_hashes(other.id, iter(asked)) == {real[2]}
    assert store.known_hashes(env.id, []) == set()


def test_newest_capture_id(store, env, other, jpeg):
    assert store.newest_capture_id(env.id) is None
    store.add_capture(env.id, jpeg(seed=1))
    second = store.add_capture(env.id, jpeg(seed=2))
    store.add_capture(other.id, jpeg(seed=3))
    assert store.newest_capture_id(env.id) == second.id
    store.add_capture(env.id, jpeg(seed=1))  # the same bytes again add nothing
    assert store.newest_capture_id(env.id) == second.id


def test_label_fingerprint_follows_the_labels_of_its_quarters_only(store, env, other, jpeg):
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(8)]
    q = caps[0].quarter
    mine = [c for c in caps if c.quarter == q]
    rest = [c for c in caps if c.quarter != q]
    before = store.label_fingerprint(env.id, (q,))
    # The recorded format: results in existing data directories carry these values.
    expected = json.dumps([[c.id, c.version, c.state] for c in mine])
    assert before == hashlib.sha256(expected.encode()).hexdigest()[:16]
    assert store.label_fingerprint(env.id, [q]) == before
    store.save_boxes(rest[0].id, [], author="a", base_version=0)  # another quarter
    store.add_capture(other.id, jpeg(seed=99))                      # another environment
    assert store.label_fingerprint(env.id, (q,)) == before
    store.save_boxes(mine[0].id, [], author="a", base_version=0)
    after_save = store.label_fingerprint(env.id, (q,))
    assert after_save != before
    store.skip(mine[1].id, author="a")
    assert store.label_fingerprint(env.id, (q,)) not in (before, after_save)
    both = store.label_fingerprint(env.id, (q, rest[0].quarter))
    assert both != store.label_fingerprint(env.id, (q,))


def test_prelabel_marks_per_model(store, env, other, jpeg):
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(4)]
    store.add_capture(other.id, jpeg(seed=99))
    store.save_boxes(caps[3].id, [], author="a", base_version=0)  # labelled: never pre-labelled
    assert [c.id for c in store.captures_to_prelabel(env.id, "gd@1")] == [c.id for c in caps[:3]]
    assert store.count_to_prelabel(env.id, "gd@1") == 3
    store.save_suggestions(caps[1].id, [Suggestion(Box(1, 1, 20, 20, 0), 0.5)], model="gd@1")
    assert store.count_to_prelabel(env.id, "gd@1") == 3  # suggestions alone are not the mark
    store.mark_prelabelled(caps[1].id, "gd@1")
    store.mark_prelabelled(caps[1].id, "gd@1")  # again: still one mark
    store.mark_prelabelled(caps[0].id, "gd@1")  # found nothing: marked all the same
    assert [c.id for c in store.captures_to_prelabel(env.id, "gd@1")] == [caps[2].id]
    assert store.count_to_prelabel(env.id, "gd@1") == 1
    assert store.count_to_prelabel(env.id, "qd25@2") == 3  # another model sees them all
    assert store.count_to_prelabel(other.id, "gd@1") == 1
    store.skip(caps[2].id, author="a")
    assert store.captures_to_prelabel(env.id, "gd@1") == [] and store.count_to_prelabel(env.id, "gd@1") == 0
    with pytest.raises(StoreError, match="no capture with id 9999"):
        store.mark_prelabelled(9999, "gd@1")


def test_settings_round_trip(store, tmp_path):
    assert store.setting("worker") is None
    assert store.setting("worker", {"poll_s": 2}) == {"poll_s": 2}
    store.set_setting("worker", {"seed": 1, "recipe": {"epochs": 3}})
    store.set_setting("other", [1, "two"])
    store.set_setting("worker", {"seed": 2})
    assert store.setting("worker") == {"seed": 2} and store.setting("other") == [1, "two"]
    with pytest.raises(StoreError, match="JSON-able"):
        store.set_setting("worker", {"seed": object()})
    assert store.setting("worker") == {"seed": 2}  # nothing half-changed
    with Store.open(store.data_dir) as again:  # kept in the data directory
        assert again.setting("worker") == {"seed": 2}


def test_only_storage_writes_sql():
    """Outside storage/, code asks the Store, the JobQueue and Results: no connection, no SQL."""
    root = Path(__file__).resolve().parents[1]
    sql = re.compile(r"\.db\b|\bdb\.execute|\bdb\[|import sqlite|\btransaction\(\) as ")
    found = [f"{path.relative_to(root)}:{number}"
             for package in ("app", "labeling", "sim", "models")
             for path in sorted((root / package).rglob("*.py"))
             for number, line in enumerate(path.read_text().splitlines(), start=1) if sql.search(line)]
    assert found == []


def test_the_deployed_model_is_the_fresh_one_trained_on_most_data(tmp_path):
    from storage import Store
    from storage.results import Results

    store = Store.open(tmp_path / "data")
    env = store.create_environment("lab")
    results = Results(store)
    for name in ("gd.pt", "gd2.pt", "qd25.pt", "qd75.pt"):
        (tmp_path / name).write_bytes(name.encode())
    general = results.add_model("general", path=tmp_path / "gd.pt")
    other = results.add_model("general", path=tmp_path / "gd2.pt")
    assert results.deployed_model(env.id) is None
    qd25 = results.add_model("qualified", path=tmp_path / "qd25.pt", environment_id=env.id, fraction=25, parent_id=general.id)
    qd75 = results.add_model("qualified", path=tmp_path / "qd75.pt", environment_id=env.id, fraction=75, parent_id=other.id)
    assert results.deployed_model(env.id).id == qd75.id
    assert results.deployed_model(env.id, parent_id=general.id).id == qd25.id
