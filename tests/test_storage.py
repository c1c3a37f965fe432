"""Store: schema, images, captures, label saves with version checks, history, cost, pre-labels."""
from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from storage import Box, DoorStatus, StaleVersion, Store, StoreError, Suggestion
from storage.schema import MIGRATIONS
from tests.conftest import encode_image, png_claiming

TABLES = {"environments", "captures", "boxes", "label_history", "label_time", "models",
          "evaluations", "jobs", "tokens", "users", "suggestions"}


def image_files(store):
    return sorted(p for p in store.images.root.rglob("*") if p.is_file())


def test_open_creates_schema_with_pragmas(store):
    assert TABLES <= set(store.db.table_names())
    assert store.db.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS)
    assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert store.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert store.db.execute("PRAGMA busy_timeout").fetchone()[0] >= 5000
    assert (store.data_dir / "doorqual.db").is_file()


def test_reopen_keeps_data_and_does_not_remigrate(tmp_path, jpeg):
    with Store.open(tmp_path) as first:
        env = first.create_environment("a")
        first.add_capture(env.id, jpeg())
    with Store.open(tmp_path) as again:
        assert [e.name for e in again.environments()] == ["a"]
        assert len(again.captures(env.id)) == 1


def test_open_refuses_a_file_and_a_non_database(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="is a file"):
        Store.open(tmp_path / "file")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "doorqual.db").write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a usable doorqual database"):
        Store.open(tmp_path / "d")


def test_newer_schema_is_refused(tmp_path):
    Store.open(tmp_path).close()
    conn = sqlite3.connect(tmp_path / "doorqual.db")
    conn.execute(f"PRAGMA user_version = {len(MIGRATIONS) + 1}")
    conn.close()
    with pytest.raises(StoreError, match="newer than this doorqual"):
        Store.open(tmp_path)


def test_environments(store):
    a = store.create_environment("a", seed=3)
    b = store.create_environment("  b ")
    assert (a.name, a.seed) == ("a", 3) and b.name == "b"
    assert [e.name for e in store.environments()] == ["a", "b"]
    assert store.environment("b") == b == store.environment(b.id)
    with pytest.raises(StoreError, match="exists already"):
        store.create_environment("a")
    with pytest.raises(StoreError, match="no environment 'zzz'"):
        store.environment("zzz")
    with pytest.raises(StoreError, match="non-empty"):
        store.create_environment("  ")


def test_add_capture_is_content_addressed(store, env, jpeg):
    data = jpeg(seed=1)
    cap = store.add_capture(env.id, data, robot="giraff-x", pose=(1, 2, 0.5), camera_height=0.7,
                            lighting="night", captured_at="2026-01-01T00:00:00Z")
    assert (cap.width, cap.height, cap.ext, cap.state, cap.version) == (320, 240, "jpg", "unlabelled", 0)
    assert cap.pose == (1.0, 2.0, 0.5) and cap.lighting == "night" and cap.robot == "giraff-x"
    path = store.image_path(cap.id)
    assert path == store.data_dir / "images" / cap.sha256[:2] / f"{cap.sha256}.jpg"
    assert path.read_bytes() == data
    assert store.add_capture(env.id, data) == cap  # same bytes -> same capture
    other = store.create_environment("other")
    shared = store.add_capture(other.id, data)  # another environment: its own row, one file
    assert shared.id != cap.id and len(image_files(store)) == 1
    rgb = store.image(cap.id)
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8


def test_png_is_kept_as_png_and_decoded_exactly(store, env):
    data = encode_image(40, 30, seed=5, fmt="PNG")
    cap = store.add_capture(env.id, data)
    assert cap.ext == "png" and store.image_path(cap.id).suffix == ".png"
    from PIL import Image
    import io
    assert np.array_equal(store.image(cap.id), np.asarray(Image.open(io.BytesIO(data))))


@pytest.mark.parametrize("data, message", [
    (encode_image(seed=2)[:2000], "truncated or corrupt"),
    (b"hello, this is text pretending to be a jpeg\n" * 20, "not a JPEG or PNG"),
    (b"", "empty"),
    (png_claiming(30000, 30000), "megapixel limit"),
], ids=["truncated-jpeg", "text-as-jpg", "zero-bytes", "png-30000x30000"])
def test_bad_images_are_refused_and_nothing_is_written(store, env, data, message):
    with pytest.raises(StoreError, match=message):
        store.add_capture(env.id, data)
    assert store.captures(env.id) == [] and image_files(store) == []


@pytest.mark.parametrize("kwargs, message", [
    ({"lighting": "dusk"}, "lighting"), ({"pose": (1, 2)}, "pose"),
    ({"pose": (1, 2, float("nan"))}, "pose"), ({"camera_height": float("inf")}, "camera height"),
])
def test_bad_capture_metadata_is_refused(store, env, jpeg, kwargs, message):
    with pytest.raises(StoreError, match=message):
        store.add_capture(env.id, jpeg(), **kwargs)
    assert image_files(store) == []


def test_save_boxes_versions_and_history(store, env, jpeg):
    cap = store.add_capture(env.id, jpeg())
    first = [Box(10, 20, 110, 220, DoorStatus.OPEN), Box(150, 30, 200, 200, DoorStatus.CLOSED)]
    cap1 = store.save_boxes(cap.id, first, author="ana", base_version=cap.version)
    assert cap1.version == 1 and cap1.labelled and store.boxes(cap.id) == first
    assert store.history(cap.id) == []  # nothing was replaced yet
    cap2 = store.save_boxes(cap.id, [], author="bo", base_version=cap1.version)
    assert cap2.version == 2 and cap2.labelled and store.boxes(cap.id) == []  # "no doors" counts
    (entry,) = store.history(cap.id)
    assert entry.boxes == first and entry.version == 1 and entry.author == "ana"
    assert entry.replaced_by == "bo" and entry.state == "labelled"
    with pytest.raises(StaleVersion, match="reload it"):
        store.save_boxes(cap.id, first, author="ana", base_version=cap1.version)
    assert store.boxes(cap.id) == [] and store.capture(cap.id).version == 2


def test_box_source_survives(store, env, jpeg):
    cap = store.add_capture(env.id, jpeg())
    store.save_boxes(cap.id, [Box(1, 1, 9, 9, 0, source="prelabel")], author="a", base_version=0)
    assert store.boxes(cap.id)[0].source == "prelabel"


@pytest.mark.parametrize("box, message", [
    (Box(-1, 0, 50, 50, 0), "outside"), (Box(0, 0, 321, 50, 0), "outside"),
    (Box(50, 0, 40, 50, 0), "x1 < x2"), (Box(0, 0, 1.5, 50, 0), "2 px"),
    (Box(0, float("nan"), 5, 50, 0), "finite"),
])
def test_invalid_boxes_change_nothing(store, env, jpeg, box, message):
    cap = store.add_capture(env.id, jpeg())
    good = Box(1, 1, 50, 50, 1)
    cap = store.save_boxes(cap.id, [good], author="a", base_version=0)
    with pytest.raises(StoreError, match=message):
        store.save_boxes(cap.id, [good, box], author="a", base_version=cap.version)
    assert store.boxes(cap.id) == [good] and store.capture(cap.id).version == cap.version


def test_skip_and_filters(store, env, jpeg):
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(8)]
    store.save_boxes(caps[0].id, [], author="a", base_version=0)
    store.save_boxes(caps[1].id, [Box(1, 1, 9, 9, 0)], author="a", base_version=0)
    skipped = store.skip(caps[1].id, author="a")
    assert skipped.state == "skipped" and store.boxes(caps[1].id) == []
    assert store.history(caps[1].id)[0].boxes == [Box(1, 1, 9, 9, 0)]
    assert [c.id for c in store.captures(env.id, labelled=True)] == [caps[0].id]
    assert len(store.captures(env.id, labelled=False)) == 7
    assert [c.id for c in store.captures(env.id, state="skipped")] == [caps[1].id]
    for q in range(1, 5):
        assert len(store.captures(env.id, quarter=q)) == 2
    counts = store.quarter_counts(env.id)
    assert sum(c.total for c in counts.values()) == 8
    assert sum(c.labelled for c in counts.values()) == 1
    assert sum(c.skipped for c in counts.values()) == 1
    with pytest.raises(StaleVersion):
        store.skip(caps[0].id, base_version=0)
    with pytest.raises(StoreError, match="quarter"):
        store.captures(env.id, quarter=5)


def test_quarter_counts_complete(store, env, jpeg):
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(4)]
    assert not any(c.complete for c in store.quarter_counts(env.id).values())
    for cap in caps:
        store.save_boxes(cap.id, [], author="a", base_version=0)
    assert all(c.complete for c in store.quarter_counts(env.id).values())


def test_label_time_and_hours(store, env, jpeg):
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(4)]
    for cap in caps:
        store.record_label_time(cap.id, 900, "ana")
    store.record_label_time(caps[0].id, 900, "ana")
    q0 = caps[0].quarter
    assert store.label_hours(env.id) == pytest.approx(1.25)
    assert store.label_hours(env.id, [q0]) == pytest.approx(0.5)
    assert store.label_hours(env.id, []) == 0.0
    for bad in (-1, float("nan"), "ten"):
        with pytest.raises(StoreError, match="label time"):
            store.record_label_time(caps[0].id, bad, "ana")
    with pytest.raises(StoreError, match="no capture"):
        store.record_label_time(9999, 1, "ana")


def test_suggestions_replace_and_sort(store, env, jpeg):
    cap = store.add_capture(env.id, jpeg())
    store.save_suggestions(cap.id, [Suggestion(Box(1, 1, 20, 20, 0), 0.4)], model="gd")
    store.save_suggestions(cap.id, [Suggestion(Box(1, 1, 20, 20, 0), 0.4),
                                    Suggestion(Box(30, 30, 90, 90, 1), 0.9)], model="gd")
    got = store.suggestions(cap.id)
    assert [s.score for s in got] == [0.9, 0.4] and got[0].model == "gd"
    assert got[0].box == Box(30, 30, 90, 90, 1) and got[0].box.source == "prelabel"
    with pytest.raises(StoreError, match="score"):
        store.save_suggestions(cap.id, [Suggestion(Box(1, 1, 20, 20, 0), 1.5)])
    assert len(store.suggestions(cap.id)) == 2


def test_foreign_keys_are_enforced(store):
    with pytest.raises(sqlite3.IntegrityError):
        with store.transaction() as db:
            db.execute("INSERT INTO boxes (capture_id, x1, y1, x2, y2, status) VALUES (99, 0, 0, 5, 5, 0)")


def test_transaction_rolls_back_on_error(store):
    with pytest.raises(RuntimeError):
        with store.transaction() as db:
            db.execute("INSERT INTO environments (name, seed, created) VALUES ('x', 1, 'now')")
            with store.transaction() as inner:  # nested: a savepoint of the outer one
                inner.execute("INSERT INTO environments (name, seed, created) VALUES ('y', 1, 'now')")
            raise RuntimeError("boom")
    assert store.environments() == []


def test_add_captures_batch_reports_each_item(store, env, jpeg):
    from storage import NewCapture

    existing = store.add_capture(env.id, jpeg(seed=0))
    batch = [NewCapture(jpeg(seed=1), robot="r1", pose=(1, 2, 3)), NewCapture(b"not an image"),
             NewCapture(jpeg(seed=0)), NewCapture(jpeg(seed=1)), NewCapture(jpeg(seed=2), lighting="dusk"),
             NewCapture(jpeg(seed=3), lighting="day")]
    results = store.add_captures(env.id, batch)
    assert results[0].robot == "r1" and results[0].pose == (1.0, 2.0, 3.0)
    assert isinstance(results[1], StoreError) and "not a JPEG" in str(results[1])
    assert results[2] == existing and results[3] == results[0]  # already there / twice in the batch
    assert isinstance(results[4], StoreError) and "lighting" in str(results[4])
    assert results[5].lighting == "day"
    assert len(store.captures(env.id)) == 3 and len(image_files(store)) == 3


def test_a_batch_in_any_order_gets_the_same_quarters(store, jpeg):
    from storage import NewCapture

    images = [jpeg(seed=i, width=16, height=12) for i in range(11)]
    got = []
    for name, order in (("a", images), ("b", images[::-1])):
        env = store.create_environment(name, seed=4)
        store.add_captures(env.id, [NewCapture(data) for data in order])
        got.append({c.sha256: c.quarter for c in store.captures(env.id)})
        sizes = [c.total for c in store.quarter_counts(env.id).values()]
        assert max(sizes) - min(sizes) <= 1
    assert got[0] == got[1]


def test_migrates_an_old_database_forward_keeping_its_data(tmp_path):
    from storage.schema import SCHEMA_1, _statements

    conn = sqlite3.connect(tmp_path / "doorqual.db", isolation_level=None)
    for statement in _statements(SCHEMA_1):
        conn.execute(statement)
    conn.execute("PRAGMA user_version = 1")
    conn.execute("INSERT INTO environments (name, seed, created) VALUES ('old', 5, 'then')")
    conn.close()
    with Store.open(tmp_path) as store:
        assert store.db.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS)
        assert store.environment("old").seed == 5


def test_a_failed_batch_write_leaves_no_file_and_no_row(store, env, jpeg):
    from storage import NewCapture

    blocker = store.images.path(__import__("hashlib").sha256(jpeg(seed=2)).hexdigest(), "jpg").parent
    blocker.parent.mkdir(parents=True, exist_ok=True)
    blocker.write_text("a file where the folder should be")  # the write of seed 2 must fail
    with pytest.raises(StoreError, match="cannot write images"):
        store.add_captures(env.id, [NewCapture(jpeg(seed=i)) for i in range(4)])
    blocker.unlink()
    assert store.captures(env.id) == [] and image_files(store) == []


def test_a_data_directory_on_a_network_file_system_is_refused(tmp_path, monkeypatch):
    from storage import filesystems

    data = tmp_path / "on-nfs"
    data.mkdir()
    mounts = tmp_path / "mounts"
    mounts.write_text(f"/dev/vda / ext4 rw 0 0\nserver:/export {tmp_path}/on-nfs nfs4 rw,relatime 0 0\n"
                      f"//nas/share {tmp_path}/with\\040space cifs rw 0 0\n")
    monkeypatch.setattr(filesystems, "MOUNTS", mounts)
    with pytest.raises(StoreError, match=r"network file system \(nfs4\).*local disk"):
        Store.open(data)
    assert not (data / "doorqual.db").exists()
    assert filesystems.network_filesystem(tmp_path / "with space" / "sub", mounts) == "cifs"
    assert filesystems.network_filesystem(tmp_path / "local", mounts) is None
    assert filesystems.filesystem_of(tmp_path / "local", mounts) == "ext4"
    assert filesystems.filesystem_of(tmp_path, tmp_path / "missing") is None
