"""The embedded default's broker (cloud_server.broker): a consumer never takes a half-written message,
and an unreadable one is dropped instead of ending the worker's consumer."""

from __future__ import annotations

import os
import threading
from queue import Empty

import pytest
from kombu import Connection, Exchange, Queue
from kombu.transport import filesystem

from cloud_server.broker import Transport, write_atomically


def _connection(tmp_path, transport=Transport) -> Connection:
    for d in ("queue", "processed", "control"):
        (tmp_path / d).mkdir(exist_ok=True)
    options = {
        "data_folder_in": str(tmp_path / "queue"),
        "data_folder_out": str(tmp_path / "queue"),
        "processed_folder": str(tmp_path / "processed"),
        "control_folder": str(tmp_path / "control"),
        "store_processed": False,
    }
    return Connection("filesystem://", transport=transport, transport_options=options)


def _message_file(tmp_path, text: bytes, stamp: int = 1) -> None:
    (tmp_path / "queue" / f"{stamp:013d}_00000000-0000-0000-0000-000000000000.celery.msg").write_bytes(text)


def test_the_settings_select_it_for_the_filesystem_broker(settings):
    assert settings.CELERY_BROKER_URL.startswith("filesystem://")  # the test settings' embedded default
    assert settings.CELERY_BROKER_TRANSPORT == "cloud_server.broker:Transport"


def test_a_message_goes_through_whole_and_leaves_no_part_file(tmp_path):
    with _connection(tmp_path) as conn:
        ch = conn.default_channel
        ch._put("celery", {"body": "x" * 100_000, "n": 1})
        assert [p.name.startswith(".") for p in (tmp_path / "queue").iterdir()] == [False]
        assert ch._get("celery") == {"body": "x" * 100_000, "n": 1}
        with pytest.raises(Empty):
            ch._get("celery")


def test_a_file_still_being_written_is_not_taken(tmp_path):
    # what a producer holds open before its rename: the consumer must leave it alone
    (tmp_path / "queue").mkdir()
    part = tmp_path / "queue" / ".0000000000001_00000000-0000-0000-0000-000000000000.celery.msg.ab12.part"
    part.write_bytes(b"")
    with _connection(tmp_path) as conn, pytest.raises(Empty):
        conn.default_channel._get("celery")
    assert part.exists()


def test_an_unreadable_message_is_dropped_and_the_next_one_is_delivered(tmp_path, caplog):
    with _connection(tmp_path) as conn:
        ch = conn.default_channel
        _message_file(tmp_path, b"", stamp=1)  # what kombu's own writer leaves between open and write
        ch._put("celery", {"n": 2})
        assert ch._get("celery") == {"n": 2}
        assert "dropped an unreadable message" in caplog.text
        assert not any((tmp_path / "queue").iterdir())


def test_kombus_own_channel_fails_on_that_file(tmp_path):
    # the defect this transport exists for: the stock consumer raises, and Celery's consumer ends with it
    with _connection(tmp_path, transport=filesystem.Transport) as conn:
        _message_file(tmp_path, b"")
        with pytest.raises(ValueError):
            conn.default_channel._get("celery")


def test_many_writers_and_a_reader_lose_nothing_and_read_nothing_partial(tmp_path):
    n_threads, per_thread = 4, 50
    with _connection(tmp_path) as conn:
        reader = conn.default_channel
        got, errors = [], []

        def write(t: int) -> None:
            with _connection(tmp_path) as c:
                for i in range(per_thread):
                    c.default_channel._put("celery", {"t": t, "i": i, "pad": "y" * 20_000})

        threads = [threading.Thread(target=write, args=(t,)) for t in range(n_threads)]
        for th in threads:
            th.start()
        while any(th.is_alive() for th in threads) or len(got) < n_threads * per_thread:
            try:
                got.append(reader._get("celery"))
            except Empty:
                if not any(th.is_alive() for th in threads):
                    break
            except ValueError as e:  # pragma: no cover (the failure this test is here to catch)
                errors.append(e)
        for th in threads:
            th.join()
    assert errors == []
    assert sorted((m["t"], m["i"]) for m in got) == [(t, i) for t in range(n_threads) for i in range(per_thread)]


def test_fanout_bindings_are_kept_and_removed(tmp_path):
    exchange = Exchange("fil.test", type="fanout")
    with _connection(tmp_path) as conn:
        a = Queue("a", exchange, channel=conn.default_channel)
        b = Queue("b", exchange, channel=conn.default_channel)
        a.declare()
        b.declare()
        ch = conn.default_channel
        assert sorted(q.queue for q in ch.get_table("fil.test")) == ["a", "b"]
        a.declare()  # binding again adds nothing
        assert len(ch.get_table("fil.test")) == 2
        conn.Producer().publish({"hello": 1}, exchange=exchange)
        assert ch._get("a") == ch._get("b")
        a.delete()
        assert [q.queue for q in ch.get_table("fil.test")] == ["b"]
    assert not [p for p in (tmp_path / "control").iterdir() if p.name.endswith(".part")]


def test_an_exchange_name_that_escapes_the_folder_is_refused(tmp_path):
    with _connection(tmp_path) as conn, pytest.raises(Exception, match="Invalid exchange name"):
        conn.default_channel._queue_bind("../evil", "", "", "q")


def test_write_atomically_leaves_nothing_when_the_folder_is_gone(tmp_path):
    with pytest.raises(OSError):
        write_atomically(str(tmp_path / "missing" / "x.msg"), b"1")
    assert not os.path.exists(tmp_path / "missing")
