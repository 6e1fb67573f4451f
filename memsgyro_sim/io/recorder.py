"""Thread-safe writer of ROS 2 MCAP files (profile ``ros2``, CDR messages) with bounded loss.

``McapRecorder`` writes what ``ros2 bag record -s mcap`` (Jazzy) writes: one ``ros2msg`` Schema
per type with rosbag2's full definition text, one Channel per topic with message encoding
``cdr`` and metadata ``offered_qos_profiles`` + ``topic_type_hash``, Messages with a
per-channel sequence number, and on ``close()`` a ``rosbag2`` Metadata record
(``serialized_metadata``: BagMetadata YAML version 9) and the summary (Statistics, chunk,
message and metadata indexes).

Crash safety: messages go into compressed chunks (zstd by default, about 1 MiB).  A background
thread closes the open chunk, flushes the file and ``fsync``s it once the oldest message not
yet on disk is ``0.8 * flush_interval_s`` old (wall clock), so no message is more than
``flush_interval_s`` from being in a complete chunk on disk.  After SIGKILL or power loss the
file has no summary, but ``memsgyro_sim.io.reader`` (and ``mcap recover``) read every complete
chunk.

Error handling: after the file is open, an ``OSError`` (disk full, I/O error) never propagates
out of ``write``/``add_metadata``/``close``.  The recorder sets ``error``, stops writing, counts
further messages as dropped and keeps returning the serialized bytes, so a ROS node can keep
publishing and report ``stats`` in /diagnostics.  Opening an unwritable path raises ``OSError``
only with ``strict=True``; otherwise it sets ``error`` the same way.  Programming errors
(unknown topic, bad timestamps, wrong message type, unknown ROS type) raise.
"""

from dataclasses import dataclass
import errno
import operator
import os
from pathlib import Path
import threading
import time
from typing import Any, Dict, Optional, Tuple, Union
import warnings

from mcap.writer import CompressionType, Writer
import yaml

from memsgyro_sim import __version__
from memsgyro_sim.io.message_definitions import (
    message_definition, MessageDefinitionNotFoundError, normalize_type_name, type_hash)
from memsgyro_sim.io.qos import (
    offered_qos_profiles_yaml, offered_qos_profiles_yaml_from_profile)

__all__ = ['McapRecorder', 'RecorderStats', 'LIBRARY_NAME']

LIBRARY_NAME = f'memsgyro_sim {__version__}'

_MAX_TIME_NS = 2 ** 64 - 1

# Chunks are closed when the oldest unflushed message reaches this fraction of
# flush_interval_s, leaving the rest of the interval for compression, write and fsync.
_FLUSH_MARGIN = 0.8

_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
    '': CompressionType.NONE,
}


@dataclass(frozen=True)
class RecorderStats:
    """Snapshot of a recorder's counters (``dataclasses.asdict`` gives a dict)."""

    path: str
    messages_written: int
    """Messages accepted into the file (on disk, or in the open chunk if no error)."""
    bytes_written: int
    """Serialized payload bytes of ``messages_written``."""
    messages_dropped: int
    """Messages lost: not written after an error or after close, or in a chunk that failed."""
    file_bytes: int
    """File size as of the last successful flush."""
    chunks_flushed: int
    """Successful time-based, metadata or close flushes."""
    last_flush_wall_time: Optional[float]
    """``time.time()`` of the last successful flush, or None."""
    error: Optional[str]
    closed: bool

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass
class _Topic:
    topic: str
    type_name: str
    qos_yaml: str
    type_hash: str
    channel_id: int
    sequence: int = 0
    count: int = 0


def _compression_type(compression: Union[str, CompressionType, None]) -> CompressionType:
    if compression is None:
        return CompressionType.NONE
    if isinstance(compression, CompressionType):
        kind = compression
    else:
        try:
            kind = _COMPRESSION[str(compression).lower()]
        except KeyError:
            raise ValueError(
                f"compression must be 'zstd', 'lz4' or 'none'; got {compression!r}") from None
    # Check the codec is importable before creating any file.
    if kind == CompressionType.ZSTD:
        import zstandard  # noqa: F401
    elif kind == CompressionType.LZ4:
        import lz4.frame  # noqa: F401
    return kind


def _check_time(name: str, value: Any, allow_zero: bool) -> int:
    try:
        if isinstance(value, bool):
            raise TypeError
        value = operator.index(value)  # int or numpy integer; not float
    except TypeError:
        raise TypeError(f'{name} must be an int of nanoseconds; got '
                        f'{type(value).__name__}') from None
    if value < 0 or (value == 0 and not allow_zero):
        # log_time 0 is a trap: a chunk's message_start_time 0 means "no messages".
        raise ValueError(f'{name} must be {"" if allow_zero else "> 0 and "}'
                         f'< 2**64 nanoseconds; got {value}')
    if value > _MAX_TIME_NS:
        raise ValueError(f'{name} must be < 2**64 nanoseconds; got {value}')
    return value


class McapRecorder:
    """Write a ROS 2 MCAP file; see the module docstring for the guarantees.

    :param path: the ``.mcap`` file to create.
    :param compression: ``'zstd'`` (default), ``'lz4'`` or ``'none'``.
    :param chunk_size: close a chunk once its uncompressed size exceeds this (bytes).
    :param flush_interval_s: bound, in wall-clock seconds, on how long a written message may
        stay off disk.  ``0`` flushes and fsyncs after every message (slow); ``None`` disables
        time-based flushing (chunks close on size and at ``close()`` only).
    :param strict: raise ``OSError`` if the file cannot be created (otherwise set ``error``).
    :param overwrite: replace an existing file (otherwise an existing file is an open error).
    :param fsync: ``os.fsync`` after each flush (protects against power loss, not only crash).
    """

    def __init__(self, path: Union[str, os.PathLike], *,
                 compression: Union[str, CompressionType, None] = 'zstd',
                 chunk_size: int = 1024 * 1024,
                 flush_interval_s: Optional[float] = 1.0,
                 strict: bool = False,
                 overwrite: bool = False,
                 fsync: bool = True) -> None:
        if flush_interval_s is not None:
            flush_interval_s = float(flush_interval_s)
            if not flush_interval_s >= 0.0:
                raise ValueError(f'flush_interval_s must be >= 0 or None; got {flush_interval_s}')
        if int(chunk_size) <= 0:
            raise ValueError(f'chunk_size must be > 0; got {chunk_size}')
        self._path = Path(path)
        self._compression = _compression_type(compression)
        self._chunk_size = int(chunk_size)
        self._flush_interval_s = flush_interval_s
        self._fsync_enabled = bool(fsync)

        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._fsync_lock = threading.Lock()

        self._fh = None
        self._writer: Optional[Writer] = None
        self._error: Optional[str] = None
        self._closed = False
        self._stopping = False
        self._flusher: Optional[threading.Thread] = None

        self._topics: Dict[str, _Topic] = {}
        self._schema_ids: Dict[str, int] = {}
        self._written = 0
        self._bytes = 0
        self._dropped = 0
        # Messages not yet handed to the OS (lost on a crash or an I/O error).
        self._unflushed = 0
        # Monotonic time of the oldest message not yet fsynced in a complete chunk: the
        # time-based flush is due flush_interval_s after it.
        self._pending_since: Optional[float] = None
        self._file_bytes = 0
        self._chunks_flushed = 0
        self._last_flush_wall: Optional[float] = None
        self._start_ns: Optional[int] = None
        self._end_ns: Optional[int] = None

        with self._lock:
            try:
                self._fh = open(self._path, 'wb' if overwrite else 'xb')
                writer = Writer(self._fh, chunk_size=self._chunk_size,
                                compression=self._compression)
                writer.start(profile='ros2', library=LIBRARY_NAME)
                # Push the magic and header to disk now, so an unusable target (e.g. a full
                # disk) is reported at open time.
                self._fh.flush()
                self._fsync_raising()
                self._file_bytes = self._fh.tell()
            except OSError as exc:
                self._record_error_locked('open', exc)
                self._close_file_quietly()
                if strict:
                    raise OSError(exc.errno, f'cannot create MCAP file {str(self._path)!r}: '
                                  f'{exc.strerror or exc}', str(self._path)) from exc
                return
            self._writer = writer
        if flush_interval_s:
            self._flusher = threading.Thread(
                target=self._flusher_main, name=f'McapRecorder-flush:{self._path.name}',
                daemon=True)
            self._flusher.start()

    # ----------------------------------------------------------------------------------------
    # public API

    @property
    def path(self) -> Path:
        return self._path

    @property
    def error(self) -> Optional[str]:
        """None while healthy; otherwise a message describing the first I/O error."""
        return self._error

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def stats(self) -> RecorderStats:
        with self._lock:
            return RecorderStats(
                path=str(self._path), messages_written=self._written,
                bytes_written=self._bytes, messages_dropped=self._dropped,
                file_bytes=self._file_bytes, chunks_flushed=self._chunks_flushed,
                last_flush_wall_time=self._last_flush_wall, error=self._error,
                closed=self._closed)

    @property
    def topics(self) -> Dict[str, str]:
        """Registered topics: ``{topic: type_name}``."""
        with self._lock:
            return {t.topic: t.type_name for t in self._topics.values()}

    def add_topic(self, topic: str, type_name: str, qos_yaml: Any = None,
                  definition: Optional[Tuple[str, str, str]] = None) -> None:
        """Register ``topic`` with ROS type ``type_name`` (``pkg/msg/Type``).

        ``qos_yaml`` is the ``offered_qos_profiles`` string (default: reliable, volatile,
        keep_last 10); an ``rclpy.qos.QoSProfile`` is converted.  ``definition`` (schema
        encoding, schema text, topic_type_hash) is what to write as another file holds it;
        by default the installed ``.msg`` files give them.  Registering the same topic
        again with the same type is a no-op; with another type it raises ``ValueError``.
        Raises ``MessageDefinitionNotFoundError`` if the type's ``.msg`` cannot be found.
        """
        if not isinstance(topic, str) or not topic:
            raise ValueError(f'topic must be a non-empty str; got {topic!r}')
        type_name = normalize_type_name(type_name)
        if qos_yaml is None:
            qos_yaml = offered_qos_profiles_yaml()
        elif not isinstance(qos_yaml, str):
            qos_yaml = offered_qos_profiles_yaml_from_profile(qos_yaml)
        if definition is not None:
            encoding, text, rihs = definition
        else:
            encoding, text = message_definition(type_name)
            try:
                rihs = type_hash(type_name)
            except MessageDefinitionNotFoundError as exc:
                warnings.warn(f'no type hash for {type_name}: {exc}; writing an empty '
                              'topic_type_hash', RuntimeWarning, stacklevel=2)
                rihs = ''
        with self._lock:
            known = self._topics.get(topic)
            if known is not None:
                if known.type_name != type_name:
                    raise ValueError(f'topic {topic!r} already registered with type '
                                     f'{known.type_name}, not {type_name}')
                return
            channel_id = 0
            if self._writer is not None:
                try:
                    schema_id = self._schema_ids.get(type_name)
                    if schema_id is None:
                        schema_id = self._writer.register_schema(
                            name=type_name, encoding=encoding, data=text.encode('utf-8'))
                        self._schema_ids[type_name] = schema_id
                    channel_id = self._writer.register_channel(
                        topic=topic, message_encoding='cdr', schema_id=schema_id,
                        metadata={'offered_qos_profiles': qos_yaml, 'topic_type_hash': rihs})
                except OSError as exc:
                    self._record_error_locked('add_topic', exc)
            self._topics[topic] = _Topic(topic=topic, type_name=type_name, qos_yaml=qos_yaml,
                                         type_hash=rihs, channel_id=channel_id)

    def write(self, topic: str, message: Any, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> bytes:
        """Write one message and return its CDR bytes (publishable with ``publish(bytes)``).

        ``message`` is a ROS message object (serialized with
        ``rclpy.serialization.serialize_message``) or already-serialized ``bytes``.
        ``log_time_ns`` must be > 0; ``publish_time_ns`` defaults to it.  Never raises for I/O
        errors (see ``error``/``stats``); raises ``KeyError`` for an unregistered topic,
        ``ValueError``/``TypeError`` for bad times or a message that cannot be serialized.
        """
        log_time_ns = _check_time('log_time_ns', log_time_ns, allow_zero=False)
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        else:
            publish_time_ns = _check_time('publish_time_ns', publish_time_ns, allow_zero=True)
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            from rclpy.serialization import serialize_message
            data = serialize_message(message)
        with self._lock:
            info = self._topics.get(topic)
            if info is None:
                raise KeyError(f'topic {topic!r} is not registered; call add_topic() first')
            if self._writer is None:
                self._dropped += 1
                return data
            try:
                info.sequence += 1
                position = self._fh.tell()
                self._writer.add_message(channel_id=info.channel_id, log_time=log_time_ns,
                                         data=data, publish_time=publish_time_ns,
                                         sequence=info.sequence)
                chunk_written = self._fh.tell() != position
                if chunk_written:
                    # The Writer closed a chunk on size (this message included): push it to
                    # the OS now, so it survives a crash and the counters know it is out.
                    self._fh.flush()
            except OSError as exc:
                # The size-triggered chunk write failed: this message and the unflushed
                # ones are lost.
                self._dropped += 1
                self._record_error_locked('write', exc)
                return data
            info.count += 1
            self._written += 1
            self._bytes += len(data)
            self._unflushed = 0 if chunk_written else self._unflushed + 1
            self._start_ns = log_time_ns if self._start_ns is None else min(
                self._start_ns, log_time_ns)
            self._end_ns = log_time_ns if self._end_ns is None else max(
                self._end_ns, log_time_ns)
            now = time.monotonic()
            if self._pending_since is None:
                self._pending_since = now
                self._cond.notify_all()
            if self._flush_interval_s is not None and (
                    now - self._pending_since >= self._flush_interval_s):
                # The flusher thread normally does this at 0.8 * interval; here only with
                # interval 0, or as a backstop when that thread is late.
                self._flush_locked(fsync=True)
        return data

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write an MCAP Metadata record (string keys and values) and flush it to disk."""
        if not isinstance(name, str) or not name:
            raise ValueError(f'metadata name must be a non-empty str; got {name!r}')
        clean = {}
        for key, value in dict(data).items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise TypeError(f'metadata {name!r}: keys and values must be str; '
                                f'got {key!r}: {type(value).__name__}')
            clean[key] = value
        with self._lock:
            if self._writer is None:
                return
            try:
                self._writer.add_metadata(name, clean)
            except OSError as exc:
                self._record_error_locked('add_metadata', exc)
                return
            self._flush_locked(fsync=True)

    def flush(self) -> None:
        """Close the open chunk, flush and fsync now (never raises for I/O errors)."""
        with self._lock:
            if self._writer is not None:
                self._flush_locked(fsync=True)

    def close(self) -> None:
        """Write the rosbag2 metadata record and the summary, then close the file.

        Idempotent; never raises for I/O errors (check ``error``).
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stopping = True
            self._cond.notify_all()
        if self._flusher is not None and self._flusher is not threading.current_thread():
            self._flusher.join()
        with self._lock:
            writer, self._writer = self._writer, None
            if writer is not None:
                try:
                    writer.add_metadata('rosbag2', {
                        'serialized_metadata': self._bag_metadata_yaml_locked()})
                    writer.finish()
                    self._fh.flush()
                    self._fsync_quietly()
                    self._mark_flushed_locked()
                except OSError as exc:
                    self._record_error_locked('close', exc)
            self._close_file_quietly()

    def __enter__(self) -> 'McapRecorder':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        state = 'closed' if self._closed else ('error' if self._error else 'open')
        return f'McapRecorder({str(self._path)!r}, {state}, {self._written} messages)'

    # ----------------------------------------------------------------------------------------
    # internals (methods ending in _locked require self._lock)

    def _record_error_locked(self, where: str, exc: BaseException) -> None:
        """Enter the error state: stop writing, count unflushed messages as dropped."""
        if self._error is None:
            detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            code = ''
            if isinstance(exc, OSError) and exc.errno is not None:
                code = f' [{errno.errorcode.get(exc.errno, exc.errno)}]'
            self._error = f'{where} {self._path}: {detail}{code}'
        lost = self._unflushed
        self._dropped += lost
        self._written -= min(lost, self._written)
        self._unflushed = 0
        self._pending_since = None
        self._writer = None
        self._cond.notify_all()

    def _finalize_chunk_locked(self) -> bool:
        """Close the open chunk and push everything to the OS; False on I/O error."""
        writer = self._writer
        try:
            if hasattr(writer, 'flush'):
                # mcap >= 1.6 (the version here): public Writer.flush() finishes the open
                # chunk (if it holds a message), writes buffered records, flushes the stream.
                writer.flush()
            else:
                # Older mcap has no public API to close a chunk early.  Rely on the private,
                # name-mangled Writer.__finalize_chunk (what finish() and the size trigger
                # call), then Writer.__flush (writes the record buffer to the stream).  Both
                # keep the Writer's chunk indexes and statistics consistent, which writing a
                # chunk by hand would not.
                writer._Writer__finalize_chunk()
                writer._Writer__flush()
                self._fh.flush()
        except OSError as exc:
            self._record_error_locked('flush', exc)
            return False
        return True

    def _flush_locked(self, fsync: bool) -> None:
        if not self._finalize_chunk_locked():
            return
        if fsync:
            try:
                self._fsync_raising()
            except OSError as exc:
                self._record_error_locked('fsync', exc)
                return
        self._mark_flushed_locked()

    def _mark_flushed_locked(self) -> None:
        self._unflushed = 0
        self._pending_since = None
        self._count_flush_locked()

    def _count_flush_locked(self) -> None:
        """Bookkeeping of a flush that reached the OS: file size, count, wall time."""
        try:
            self._file_bytes = self._fh.tell()
        except (OSError, ValueError):
            pass
        self._chunks_flushed += 1
        self._last_flush_wall = time.time()

    def _fsync_raising(self) -> None:
        if not self._fsync_enabled or self._fh is None:
            return
        with self._fsync_lock:
            try:
                os.fsync(self._fh.fileno())
            except OSError as exc:
                # A pipe or character device (e.g. /dev/null) cannot be synced: not an error.
                if exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
                    raise

    def _fsync_quietly(self) -> None:
        try:
            self._fsync_raising()
        except OSError as exc:
            self._record_error_locked('fsync', exc)

    def _close_file_quietly(self) -> None:
        fh, self._fh = self._fh, None
        if fh is None:
            return
        try:
            fh.close()
        except OSError as exc:
            # Data still buffered after an earlier error; the file is already marked bad.
            if self._error is None:
                self._record_error_locked('close', exc)

    def _flusher_main(self) -> None:
        """Background thread: flush once the oldest unflushed message is due."""
        interval = self._flush_interval_s * _FLUSH_MARGIN
        while True:
            with self._cond:
                while not self._stopping and (
                        self._writer is None or self._pending_since is None):
                    self._cond.wait()
                if self._stopping:
                    return
                remaining = self._pending_since + interval - time.monotonic()
                if remaining > 0:
                    self._cond.wait(remaining)
                    continue
                if not self._finalize_chunk_locked():
                    continue
                # Everything accepted so far is now in the OS; fsync outside the main lock so
                # writers are not blocked by the disk.
                pending = self._unflushed
                self._unflushed = 0
                self._pending_since = None
            try:
                self._fsync_raising()
            except OSError as exc:
                with self._lock:
                    self._unflushed += pending
                    self._record_error_locked('fsync', exc)
                continue
            with self._lock:
                if self._writer is not None:
                    self._count_flush_locked()

    def _bag_metadata_yaml_locked(self) -> str:
        """Serialize BagMetadata (version 9) as rosbag2's update_metadata() does."""
        count = sum(t.count for t in self._topics.values())
        start = self._start_ns if self._start_ns is not None else 0
        duration = (self._end_ns - self._start_ns) if self._start_ns is not None else 0
        name = self._path.name
        meta = {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.topic,
                        'type': t.type_name,
                        'serialization_format': 'cdr',
                        # Version 9 holds the profiles as a YAML sequence (rosbag2_storage
                        # yaml.hpp); the channel metadata keeps them as a string.
                        'offered_qos_profiles': yaml.safe_load(t.qos_yaml) or [],
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.count,
                }
                for t in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [{
                'path': name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': count,
            }],
            'custom_data': {},
            'ros_distro': 'jazzy',
        }
        return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)
