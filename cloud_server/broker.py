"""kombu's filesystem transport, made safe for a producer and a consumer in different processes.

The embedded default runs Celery over kombu's filesystem transport: a message is a file in a folder.
kombu 5.7 writes a message by opening its final name and then writing to it, and takes it by renaming
whatever file it lists; its locks are advisory and the consumer never takes them. A worker that lists
the folder between the web's ``open`` and its ``write`` takes an empty file, fails to decode it, and
the exception ends the worker's consumer: the task is lost and nothing runs until someone restarts it.
CI met this once (2026-12-24, the demo test: round 1 stayed pending for 17 min).

This transport writes each message under a name the consumer ignores (a leading dot) and renames it to
its final name when it is complete, so a listed message is always whole (``os.replace`` within one
folder is atomic). A file that still cannot be decoded (written by something else, or damaged) is
logged and dropped instead of ending the consumer. The exchange table (fanout bindings) is written the
same way, by write-and-rename, so a reader never sees it half written.

Selected by ``CELERY_BROKER_TRANSPORT`` in the settings whenever the broker URL is ``filesystem://``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import uuid
from queue import Empty
from time import monotonic

from kombu.exceptions import ChannelError
from kombu.transport import filesystem
from kombu.utils.encoding import bytes_to_str, str_to_bytes
from kombu.utils.json import dumps, loads

log = logging.getLogger(__name__)

PART_PREFIX = "."  # kombu's consumer matches "<stamp>_<uuid>.<queue>.msg": a dotted name is never taken


def write_atomically(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` so that no reader ever sees a partial file: a hidden sibling, then rename."""
    folder, name = os.path.split(path)
    part = os.path.join(folder, f"{PART_PREFIX}{name}.{uuid.uuid4().hex}.part")
    try:
        with open(part, "wb") as f:
            f.write(data)
        os.replace(part, path)
    except OSError:
        with contextlib.suppress(OSError):
            os.unlink(part)
        raise


class Channel(filesystem.Channel):
    """A filesystem channel whose writes are atomic and whose reads survive an unreadable file."""

    def _put(self, queue, payload, **kwargs):
        name = f"{round(monotonic() * 1000)}_{uuid.uuid4()}.{queue}.msg"
        path = os.path.join(self.data_folder_out, name)
        try:
            write_atomically(path, str_to_bytes(dumps(payload)))
        except OSError as exc:
            raise ChannelError(f"Cannot add file {path!r} to directory") from exc

    def _get(self, queue):
        # kombu's _get removes each file it takes (store_processed off), so a bad one is taken only once
        # and this loop ends: with the next good message, or with Empty when the queue has none
        while True:
            try:
                return super()._get(queue)
            except ValueError as e:  # json.JSONDecodeError is a ValueError
                log.error("broker: dropped an unreadable message on queue %r (%s)", queue, e)

    def get_table(self, exchange):
        file = self._exchange_file(exchange)
        try:
            with file.open("r") as f:
                text = f.read()
        except FileNotFoundError:
            return []
        except OSError as exc:
            raise ChannelError(f"Cannot open {file}") from exc
        if not text:
            return []
        return [filesystem.exchange_queue_t(*q) for q in loads(bytes_to_str(text))]

    def _write_table(self, exchange, queues) -> None:
        file = self._exchange_file(exchange)
        try:
            write_atomically(str(file), str_to_bytes(dumps(queues)))
        except OSError as exc:
            raise ChannelError(f"Cannot open {file}") from exc

    def _queue_bind(self, exchange, routing_key, pattern, queue):
        self.control_folder.mkdir(exist_ok=True)
        value = filesystem.exchange_queue_t(routing_key or "", pattern or "", queue or "")
        with self._table_lock(exchange):
            queues = self.get_table(exchange)
            if value not in queues:
                self._write_table(exchange, [value, *queues])

    def _delete(self, queue, exchange, routing_key, pattern, *args, **kwargs):
        super(filesystem.Channel, self)._delete(queue, exchange, routing_key, pattern, *args, **kwargs)
        value = filesystem.exchange_queue_t(routing_key or "", pattern or "", queue or "")
        with self._table_lock(exchange):
            queues = self.get_table(exchange)
            if value in queues:
                self._write_table(exchange, [q for q in queues if q != value])

    def _table_lock(self, exchange):
        """An exclusive lock on a side file, so that two binders never lose each other's queue."""
        file = self._exchange_file(exchange)  # validates the name first, as kombu does
        return _FileLock(file.with_name(f"{file.name}.lock"))


class _FileLock:
    def __init__(self, path):
        self.path, self.f = path, None

    def __enter__(self):
        self.f = open(self.path, "a")  # held until __exit__
        filesystem.lock(self.f, filesystem.LOCK_EX)
        return self

    def __exit__(self, *exc):
        try:
            filesystem.unlock(self.f)
        finally:
            self.f.close()


class Transport(filesystem.Transport):
    """kombu's filesystem transport with :class:`Channel`."""

    Channel = Channel


__all__ = ["Channel", "Empty", "Transport", "write_atomically"]
