"""CDR bytes of many ROS 2 messages of one fixed layout at once, without ROS.

A gyro run writes seven messages per 1 ms output sample, and within a run each topic's
strings (frame id, joint names) and sequence lengths never change, so every message of a
topic has the same bytes but for its numbers at fixed offsets.  ``CdrLayout`` describes
such a message once, field by field in its ``.msg`` order, and ``encode`` fills the numbers
of a whole chunk of samples into a numpy structured array.  Building and serializing each
message with rclpy took 30-50 us; rosbags serializes one message at a time too, so no
library does this part.

Encoding (what rmw_fastrtps_cpp writes in Jazzy; OMG DDS-XTypes 1.3, 7.4.3, XCDR version 1,
little-endian): the encapsulation header ``00 01 00 00``; after it, each primitive aligned
to its own size (counted from the end of the header); a string as a uint32 length that
counts its terminating NUL, then its bytes and the NUL; a sequence as a uint32 element
count, then the elements; a fixed array as its elements.  tests/test_cdr.py checks the
bytes against rclpy's ``serialize_message``.
"""

from __future__ import annotations

from typing import List, Mapping, Sequence

import numpy as np

__all__ = ['CdrLayout']

_HEADER = b'\x00\x01\x00\x00'      # CDR_LE encapsulation


class CdrLayout:
    """The byte layout of one message type with fixed strings and sequence lengths.

    Built by chaining calls in field order; ``encode`` then gives the messages' bytes.
    """

    def __init__(self) -> None:
        self._template = bytearray(_HEADER)
        self._names: List[str] = []
        self._formats: List[object] = []
        self._offsets: List[int] = []
        self._dtype = None

    def _align(self, size: int) -> None:
        self._template += bytes(-(len(self._template) - len(_HEADER)) % size)

    def _put(self, dtype: str, values: Sequence) -> 'CdrLayout':
        array = np.asarray(values, dtype=dtype)
        self._align(array.itemsize)
        self._template += array.tobytes()
        return self

    def _field(self, name: str, dtype: str, count: int) -> 'CdrLayout':
        if name in self._names:
            raise ValueError(f'field {name!r} is in the layout twice')
        self._align(np.dtype(dtype).itemsize)
        self._names.append(name)
        self._formats.append(dtype if count == 1 else (dtype, (count,)))
        self._offsets.append(len(self._template))
        self._template += bytes(np.dtype(dtype).itemsize * count)
        self._dtype = None
        return self

    def doubles(self, values: Sequence[float]) -> 'CdrLayout':
        """float64 values that are the same in every message (a fixed array or fields)."""
        return self._put('<f8', values)

    def float64(self, name: str, count: int = 1) -> 'CdrLayout':
        """``count`` float64 fields (a fixed array, or consecutive fields) set per message."""
        return self._field(name, '<f8', count)

    def sequence(self, count: int) -> 'CdrLayout':
        """The element count of a sequence; its elements follow."""
        return self._put('<u4', [count])

    def string(self, text: str) -> 'CdrLayout':
        data = text.encode('utf-8')
        self._put('<u4', [len(data) + 1])
        self._template += data + b'\x00'
        return self

    def strings(self, texts: Sequence[str]) -> 'CdrLayout':
        """A ``string[]`` field."""
        self.sequence(len(texts))
        for text in texts:
            self.string(text)
        return self

    def header(self, frame_id: str) -> 'CdrLayout':
        """std_msgs/Header: the stamp (fields ``sec``, ``nanosec``) and a fixed frame id."""
        self._field('sec', '<i4', 1)
        self._field('nanosec', '<u4', 1)
        return self.string(frame_id)

    @property
    def size(self) -> int:
        """Bytes per message."""
        return len(self._template)

    def encode(self, n: int, values: Mapping[str, object]) -> List[bytes]:
        """The bytes of ``n`` messages; ``values[name]`` is a scalar or has n rows."""
        if set(values) != set(self._names):
            raise ValueError(f'values for {sorted(values)}, the layout has {sorted(self._names)}')
        if self._dtype is None:
            self._dtype = np.dtype({'names': self._names, 'formats': self._formats,
                                    'offsets': self._offsets, 'itemsize': self.size})
        out = np.empty(n, self._dtype)
        out.view(np.uint8).reshape(n, self.size)[:] = np.frombuffer(self._template, np.uint8)
        for name, value in values.items():
            out[name] = value
        raw = out.tobytes()
        size = self.size
        return [raw[k * size:(k + 1) * size] for k in range(n)]
