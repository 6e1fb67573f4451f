"""Recording a gyro run to MCAP: what both ``gyro_node`` and ``memsgyro simulate --out`` write.

``RunRecording`` opens a ``memsgyro_sim.io.recorder.McapRecorder`` (ros2 profile, zstd
chunks, a chunk flushed and fsynced at least every second so a SIGKILL loses at most one
second), registers every output topic, command topic, ``/diagnostics`` and
``/parameter_events`` (the node's parameter changes at run time) with the QoS the node
offers, and writes the metadata that makes the run reproducible from the file alone:

- ``memsgyro_sim``: package ``version``, ``source`` (``gyro_node`` or ``memsgyro simulate``),
  ``seed``, ``device`` name, ``start_time_ns`` (the stamp of sim time 0; written when the
  simulation starts, e.g. at the first /clock in external mode), and the device's
  ``rate_axis``, ``output_rate`` [Hz], ``rate_variance`` [(rad/s)^2], ``scale_factor``
  [m/(rad/s)], ``full_scale`` [rad/s] and ``drive_mode``;
- ``device``: ``yaml``, the device file's text, and ``name``;
- ``parameters``: ``params_file``, a ``--params-file`` YAML with the node's parameters
  (for ``gyro_node --ros-args --params-file``; point ``device`` at the stored YAML).

Log times (and publish times) are the messages' sim stamps in nanoseconds; a command is
logged at the sim stamp at which it was received (at least 1 ns: MCAP reserves 0).  I/O
errors never propagate: ``error`` says what failed, and the caller keeps publishing.
"""

import os
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Tuple, Union

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import QoSProfile

from memsgyro_sim import __version__
from memsgyro_sim.analysis.recorded_run import (DEVICE_METADATA_KEY, DEVICE_METADATA_NAME,
                                                RUN_METADATA_NAME)
from memsgyro_sim.io.recorder import McapRecorder, RecorderStats
from memsgyro_sim.ros.messages import (
    COMMAND_QOS, COMMAND_TOPICS, DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC, OUTPUT_QOS, OUTPUT_TOPICS,
    PARAMETER_EVENTS_QOS, PARAMETER_EVENTS_TOPIC, type_name)
from memsgyro_sim.ros.parameters import parameters_yaml

__all__ = ['RunRecording', 'default_topic_names', 'emit', 'run_topics']

FLUSH_INTERVAL_S = 1.0


def default_topic_names(namespace: str = '/') -> Dict[str, str]:
    """``{relative: absolute}`` for every output and command topic under ``namespace``."""
    prefix = '/' + namespace.strip('/')
    prefix = '' if prefix == '/' else prefix
    return {rel: f'{prefix}/{rel}' for rel in list(OUTPUT_TOPICS) + list(COMMAND_TOPICS)}


def run_topics(names: Mapping[str, str]) -> Dict[str, Tuple[Any, QoSProfile]]:
    """``{absolute topic: (message class, QoS)}`` of a run, from ``{relative: absolute}``."""
    topics: Dict[str, Tuple[Any, QoSProfile]] = {}
    for rel, cls in OUTPUT_TOPICS.items():
        topics[names[rel]] = (cls, OUTPUT_QOS)
    for rel, cls in COMMAND_TOPICS.items():
        topics[names[rel]] = (cls, COMMAND_QOS)
    topics[DIAGNOSTICS_TOPIC] = (DiagnosticArray, DIAGNOSTICS_QOS)
    topics[PARAMETER_EVENTS_TOPIC] = (ParameterEvent, PARAMETER_EVENTS_QOS)
    return topics


class RunRecording:
    """One run's MCAP file: topics registered and metadata written on construction."""

    def __init__(self, path: Union[str, os.PathLike], names: Mapping[str, str], *,
                 source: str, node_name: str, sim, device_name: str, device_yaml: str,
                 seed: int, parameters: Dict[str, Any], start_time_ns: Optional[int],
                 overwrite: bool = False) -> None:
        self._names = dict(names)
        self._recorder = McapRecorder(path, compression='zstd',
                                      flush_interval_s=FLUSH_INTERVAL_S, overwrite=overwrite)
        for topic, (cls, qos) in run_topics(self._names).items():
            self._recorder.add_topic(topic, type_name(cls), qos)
        self._sim = sim
        self._run = {'version': __version__, 'source': source, 'seed': str(int(seed)),
                     'device': device_name}
        if start_time_ns is not None:
            self.start(start_time_ns)
        self._recorder.add_metadata(DEVICE_METADATA_NAME, {'name': device_name,
                                                           DEVICE_METADATA_KEY: device_yaml})
        self._recorder.add_metadata('parameters', {
            'params_file': parameters_yaml(node_name, parameters)})

    def start(self, start_time_ns: int) -> None:
        """Write the ``memsgyro_sim`` record once the stamp of sim time 0 is known, with the
        simulator's figures as they are then (an open-loop calibration is done by then)."""
        if self._run is not None:
            self._recorder.add_metadata(RUN_METADATA_NAME, {
                **self._run_record(), 'start_time_ns': str(int(start_time_ns))})
            self._run = None

    def _run_record(self) -> Dict[str, str]:
        """The ``memsgyro_sim`` record but ``start_time_ns``, from the simulator as it is now."""
        sim = self._sim
        return {**self._run, 'rate_axis': str(int(sim.rate_axis)),
                'output_rate': repr(1.0 / float(sim.output_period)),
                'rate_variance': repr(float(sim.rate_variance)),
                'scale_factor': repr(float(sim.scale_factor)),
                'full_scale': repr(float(sim.full_scale)), 'drive_mode': str(sim.drive_mode)}

    @property
    def path(self):
        return self._recorder.path

    @property
    def error(self) -> Optional[str]:
        return self._recorder.error

    @property
    def stats(self) -> RecorderStats:
        return self._recorder.stats

    def write(self, relative_or_absolute: str, message: Any, t_ns: int) -> bytes:
        """Write ``message`` at sim stamp ``t_ns``; return its CDR bytes (to publish)."""
        topic = self._names.get(relative_or_absolute, relative_or_absolute)
        return self._recorder.write(topic, message, max(int(t_ns), 1))

    def diagnostics_values(self) -> Dict[str, str]:
        """Recorder counters for /diagnostics (plus 'error' when failed)."""
        s = self.stats
        values = {'path': s.path, 'messages written': str(s.messages_written),
                  'messages dropped': str(s.messages_dropped), 'file bytes': str(s.file_bytes)}
        if s.error:
            values['error'] = s.error
        return values

    def close(self) -> None:
        """Finish the file (summary, statistics); idempotent, never raises for I/O errors.

        A run whose start stamp never became known (no /clock arrived) gets its
        ``memsgyro_sim`` record here, without ``start_time_ns``.
        """
        if self._run is not None and not self._recorder.closed:
            self._recorder.add_metadata(RUN_METADATA_NAME, self._run_record())
            self._run = None
        self._recorder.close()


def emit(stamped_messages: Iterable[Tuple[int, List[Tuple[str, Any]]]],
         recording: Optional[RunRecording],
         publish: Optional[Callable[[str, Any], None]] = None) -> int:
    """Record and/or publish ``(t_ns, [(topic, message), ...])`` groups; return the count.

    With a recording, each message is serialized once: the recorder returns the CDR bytes
    and those are what ``publish(topic, data)`` gets.  Without one, ``publish`` gets the
    message object.
    """
    count = 0
    for t_ns, group in stamped_messages:
        for topic, message in group:
            data = message if recording is None else recording.write(topic, message, t_ns)
            if publish is not None:
                publish(topic, data)
            count += 1
    return count
