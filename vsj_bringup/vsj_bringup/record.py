"""`vsj-record`: record the contract topics into a rosbag2 bag (MCAP or sqlite3) via rosbags.

    vsj-record -o DIR [--storage mcap|sqlite3] [--topics T ...] [--joints N] [--flush-period S]
               [--ros-args ...]
    vsj-record --recover DIR       # make a bag readable again after the recorder was SIGKILLed

* Subscriptions take the serialized CDR bytes (`raw=True`): nothing is deserialized or
  re-serialized, the bytes on the wire are the bytes in the bag. Each callback also takes
  whatever else is queued on its subscription (up to 1000), which avoids the executor's
  per-message cost: ~80,000 messages/s taken from a full queue (sqlite3 ~120,000), against
  ~4,500 through the executor alone. Queues are reliable, keep-last 5000 per topic (5 s of
  1 kHz traffic; FastDDS caps a reader at 5000 samples whatever the depth).
* The bag is rosbag2 metadata version 9 (Jazzy) with each topic's offered QoS in
  metadata.yaml and in the MCAP channel metadata, in the form `ros2 bag record` writes them
  (lower-case policy names, {sec, nsec} durations). For the contract topics the offered
  QoS is the publishers' profile from vsj_msgs_py.qos, resolved the way the rmw reports it
  (liveliness automatic, unset durations infinite) and keeping history/depth, which
  discovery cannot report. Topics outside the contract (`--topics`, remapped names) are
  subscribed once they appear in the graph, with the type and QoS the graph reports.
* Timestamps, as `ros2 bag record` in Jazzy: the middleware's reception time of each
  message (system clock), so the bag's time axis is wall time even when the recorder lags
  (`vsj-analyze` takes wall_time_s from it); with `use_sim_time:=true` the node's ROS
  clock (/clock) when the message is taken. The clock used is stored in the bag's
  custom_data (`vsj_record.receive_clock`: system | ros). Physics time is in the messages
  (header stamps, the signals' `t`), never in the bag timestamps.
* Stopping: SIGINT or SIGTERM stops spinning, drains what the subscriptions have already
  received (until 0.2 s without a message, at most 2 s), then closes the bag (index and
  metadata.yaml) and exits 0: every message received before the signal is in the bag.
* SIGKILL: rosbags keeps the open MCAP chunk (up to 1 MiB) in memory and writes the index
  and metadata.yaml only on close; sqlite3 commits only on close. The recorder therefore
  closes the MCAP chunk and flushes it to the OS (sqlite3: commits) every `flush_period`
  (0.5 s): a SIGKILL loses at most the last flush period plus what was still queued in the
  subscriptions. The killed bag has no metadata.yaml (and an MCAP file without summary or
  footer); `vsj-record --recover DIR` rewrites it as a complete bag and keeps the original
  file as `<file>.damaged`. Data already handed to the OS survives a process kill, not a
  power cut (no fsync).
* An existing output path, or one that cannot be created, is an error naming the path
  (exit code 2); a bag is never overwritten.
"""
import argparse
import importlib
import inspect
import shutil
import signal
import sqlite3
import sys
import time
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import McapReader

from vsj_msgs_py import bag, contract, qos
from vsj_msgs_py.env import use_localhost_discovery

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
STORAGE_SUFFIX = {'mcap': '.mcap', 'sqlite3': '.db3'}
FLUSH_PERIOD_S = 0.5          # bound of the SIGKILL loss (plus the subscription backlog)
DISCOVERY_PERIOD_S = 0.5      # graph poll for topics outside the contract
BATCH = 1000                  # messages taken per subscription callback
RECORD_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
CUSTOM_CLOCK_KEY = 'vsj_record.receive_clock'      # 'system' | 'ros' (use_sim_time)

# What each contract topic's publisher offers (vsj_msgs_py.qos is the single source).

_INFINITE = QosTime(9223372036, 854775807)     # RMW_DURATION_INFINITE, as Jazzy writes it
_WITH_INFO = inspect.Signature([inspect.Parameter(p, inspect.Parameter.POSITIONAL_ONLY)
                                for p in ('data', 'info')])


def contract_topics(n=1):
    """{topic: contract topic} of n joints: every contract topic, a per-joint one
    (contract.PER_JOINT_TOPICS) as its n topics (contract.joint_topic: /vsj/stiffness_1 ...)
    with the type and QoS of the contract topic it is one joint's of."""
    out = {}
    for topic in contract.TOPIC_TYPES:
        if topic in contract.PER_JOINT_TOPICS:
            out.update({contract.joint_topic(topic, i, n): topic for i in range(1, n + 1)})
        else:
            out[topic] = topic
    return out


class RecorderError(RuntimeError):
    """The bag cannot be written or recovered (message names the path)."""


def rosbags_qos(profile):
    """rclpy QoSProfile -> rosbags Qos, resolved as the rmw reports an offer.

    The enum values of rclpy and rosbags are both rmw's. Unset (0) durations mean "infinite"
    and system-default liveliness means "automatic" to the rmw; writing the resolved values
    is what `ros2 bag record` does from discovery.
    """
    def duration(d):
        ns = d.nanoseconds
        return _INFINITE if ns == 0 else QosTime(*divmod(ns, 1_000_000_000))

    liveliness = QosLiveliness(profile.liveliness.value)
    if liveliness == QosLiveliness.SYSTEM_DEFAULT:
        liveliness = QosLiveliness.AUTOMATIC
    return Qos(QosHistory(profile.history.value), profile.depth,
               QosReliability(profile.reliability.value),
               QosDurability(profile.durability.value), duration(profile.deadline),
               duration(profile.lifespan), liveliness,
               duration(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


def message_class(msgtype):
    """'pkg/msg/Type' -> the rclpy message class."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def open_writer(path, storage):
    """A rosbags Writer opened on a new directory; RecorderError if that is impossible."""
    path = Path(path)
    if storage not in STORAGES:
        raise RecorderError(f'unknown storage {storage!r}: choose one of {sorted(STORAGES)}')
    if path.exists() or path.is_symlink():
        raise RecorderError(f'output {path} already exists; vsj-record never overwrites a '
                            'bag: choose another -o or remove it')
    writer = Writer(path, version=bag.BAG_VERSION, storage_plugin=STORAGES[storage])
    try:
        writer.open()
    except WriterError as exc:        # created by someone else in between
        raise RecorderError(str(exc)) from None
    except OSError as exc:
        raise RecorderError(f'cannot create bag directory {path}: '
                            f'{exc.strerror or exc}') from None
    return writer


class BagRecorder(Node):
    """Records topics into a new rosbag2 bag at `output` (see the module docstring).

    output: bag directory (must not exist); storage: 'mcap' | 'sqlite3'; topics: names to
    record (default: every contract topic of `joints` joints, `contract_topics`);
    flush_period_s: SIGKILL loss bound [s].
    Node keyword arguments (context, parameter_overrides, ...) pass through, so the recorder
    runs in-process next to other nodes in one executor. Call `drain(executor)` and then
    `close()` (or `destroy_node()`) from the executor's thread when done; the flush timer
    and the subscriptions share the node's default (mutually exclusive) callback group.
    """

    def __init__(self, output, storage='mcap', topics=None, flush_period_s=FLUSH_PERIOD_S,
                 node_name='vsj_record', joints=1, **node_kwargs):
        writer = open_writer(output, storage)
        try:
            super().__init__(node_name, **node_kwargs)
        except BaseException:
            writer.abort()
            raise
        self._writer = writer
        self.path = Path(output)
        self.storage = storage
        self.counts = {}                 # resolved topic -> messages written
        self._typestore = bag.typestore()
        self._sim_time = self.get_parameter('use_sim_time').value
        writer.set_custom_data(CUSTOM_CLOCK_KEY, 'ros' if self._sim_time else 'system')
        self._pending = set()
        known = contract_topics(joints)
        for topic in (known if topics is None else topics):
            if topic in known:
                base = known[topic]
                self._record(topic, contract.TOPIC_TYPES[base],
                             [rosbags_qos(qos.TOPIC_QOS[base])], RECORD_QOS)
            else:
                self._pending.add(self.resolve_topic_name(topic))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(flush_period_s, self.flush, clock=steady)
        if self._pending:
            self._discovery = self.create_timer(DISCOVERY_PERIOD_S, self._discover,
                                                clock=steady)
        self.get_logger().info(f'recording {len(self.counts) + len(self._pending)} topics '
                               f'to {self.path} ({storage})')

    @property
    def total(self):
        """Messages written so far (all topics)."""
        return sum(self.counts.values())

    def _record(self, topic, msgtype, offered, sub_qos):
        msg_cls = message_class(msgtype)
        name = self.resolve_topic_name(topic)    # after remapping: the name the data has
        conn = self._writer.add_connection(name, msgtype, typestore=self._typestore,
                                           offered_qos_profiles=offered)
        self.counts[name] = 0
        write, counts = self._writer.write, self.counts
        if self._sim_time:
            clock = self.get_clock()

            def stamp(info):
                return clock.now().nanoseconds
        else:
            def stamp(info):
                return info['received_timestamp']
        sub = None

        def on_message(*args):
            # rclpy 7.1.6: SingleThreadedExecutor calls cb(data, info), EventsExecutor passes
            # the (data, info) tuple as one argument.
            data, info = args if len(args) == 2 else args[0]
            write(conn, stamp(info), data)
            n = 1
            # Take the rest of the queue here: an executor round costs ~150 us per message,
            # a take ~5 us. Bounded so the other topics and the flush timer get their turn.
            with sub.handle:
                while n < BATCH and (taken := sub.handle.take_message(msg_cls, True)):
                    write(conn, stamp(taken[1]), taken[0])
                    n += 1
            counts[name] += n
        on_message.__signature__ = _WITH_INFO     # so that rclpy hands over the message info
        sub = self.create_subscription(msg_cls, name, on_message, sub_qos, raw=True)

    def _discover(self):
        """Subscribe to pending topics that have appeared, with their graph type and QoS."""
        for name, types in self.get_topic_names_and_types():
            if name not in self._pending:
                continue
            self._pending.discard(name)
            offers = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
            sub_qos = QoSProfile(depth=RECORD_QOS.depth, reliability=(
                ReliabilityPolicy.RELIABLE
                if all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
                else ReliabilityPolicy.BEST_EFFORT))        # as ros2 bag adapts
            if types[0] not in self._typestore.fielddefs:
                self.get_logger().error(f'{name}: type {types[0]} is not in the rosbags Jazzy '
                                        'typestore; not recorded')
                continue
            try:
                self._record(name, types[0], [rosbags_qos(o) for o in offers], sub_qos)
            except (ImportError, AttributeError):
                self.get_logger().error(f'{name}: no Python message package for {types[0]} '
                                        'here; not recorded')
        if not self._pending:
            self._discovery.cancel()

    def flush(self):
        """Hand everything written so far to the OS (bounds the loss on SIGKILL).

        rosbags 0.11.9 has no public flush: the MCAP writer keeps the open chunk in a
        BytesIO until it exceeds 1 MiB, and the sqlite3 writer commits only on close.
        """
        plugin = self._writer.storage if self._writer is not None else None
        if plugin is None:
            return
        if self.storage == 'mcap':
            if plugin.chunk.msgs:              # a chunk with messages in it is open
                plugin.close_chunk()
            plugin.bio.flush()
        else:
            plugin.conn.commit()

    def drain(self, executor, idle_s=0.2, timeout_s=2.0):
        """Spin until no message arrived for `idle_s` (at most `timeout_s`) [s].

        Takes what the subscriptions have already received before the bag is closed.
        Returns the number of messages written while draining.
        """
        start = seen = self.total
        now = time.monotonic()
        deadline, quiet_since = now + timeout_s, now
        while now < deadline and now - quiet_since < idle_s:
            executor.spin_once(timeout_sec=idle_s / 4)
            now = time.monotonic()
            if self.total != seen:
                seen, quiet_since = self.total, now
        return self.total - start

    def close(self):
        """Stop recording and finish the bag (index, metadata.yaml). Idempotent."""
        if self._writer is None:
            return
        for sub in list(self.subscriptions):
            self.destroy_subscription(sub)
        writer, self._writer = self._writer, None
        writer.close()
        self.get_logger().info(f'{self.path}: {self.total} messages '
                               f'({", ".join(f"{t} {n}" for t, n in self.counts.items())})')

    def destroy_node(self):
        self.close()
        super().destroy_node()


# --- recovery after SIGKILL ---------------------------------------------------------------------
def _mcap_complete_end(path):
    """Offset after the last complete top-level MCAP record, and the data start offset.

    A killed writer leaves the file cut anywhere (normally after a flushed chunk and its
    message indexes). Records are opcode (1 byte) + length (uint64 LE) + content.
    """
    size = path.stat().st_size
    with path.open('rb') as f:
        if f.read(8) != b'\x89MCAP0\r\n':
            raise RecorderError(f'{path} is not an MCAP file')
        pos, data_start = 8, None
        while pos + 9 <= size:
            f.seek(pos)
            head = f.read(9)
            end = pos + 9 + int.from_bytes(head[1:], 'little')
            if end > size:
                break
            pos = end
            if data_start is None:
                data_start = pos                # after the header record
            if head[0] == 0x0F:                 # data end: the writer finished the data
                break
    if data_start is None:
        raise RecorderError(f'{path}: no complete header record')
    return data_start, pos


def _salvage_mcap(path):
    """(connections, message iterator) of the complete records of a truncated MCAP file.

    Reuses rosbags' own linear scan over the complete part (it needs no summary).
    """
    reader = McapReader(path)
    reader.data_start, reader.data_end = _mcap_complete_end(path)
    reader.bio = path.open('rb')
    reader.meta_scan()
    index = {c.id: k for k, c in enumerate(reader.connections)}
    conns = [(c.topic, c.msgtype, c.ext.offered_qos_profiles) for c in reader.connections]

    def messages():
        try:
            for conn, timestamp, data in reader.messages_scan(reader.connections):
                yield index[conn.id], timestamp, data
        finally:
            reader.bio.close()
    return conns, messages()


def _salvage_sqlite3(path):
    """(connections, message iterator) of the committed part of a sqlite3 bag.

    Opening the database rolls back a hot journal left by the killed writer.
    """
    db = sqlite3.connect(path)
    rows = db.execute('SELECT id, name, type, offered_qos_profiles FROM topics '
                      'ORDER BY id').fetchall()
    conns = [(name, msgtype, parse_qos(offered)) for _, name, msgtype, offered in rows]
    index = {row[0]: k for k, row in enumerate(rows)}

    def messages():
        try:
            for topic_id, timestamp, data in db.execute(
                    'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id'):
                yield index[topic_id], timestamp, data
        finally:
            db.close()
    return conns, messages()


def recover(path):
    """Rewrite a bag left without metadata.yaml (recorder killed) as a complete bag.

    Keeps every complete MCAP chunk (sqlite3: every committed transaction); the original
    storage file is kept next to it as `<file>.damaged`. Returns {topic: messages}.
    """
    path = Path(path)
    if not path.is_dir():
        raise RecorderError(f'{path} is not a bag directory')
    if (path / 'metadata.yaml').exists():
        raise RecorderError(f'{path} has a metadata.yaml: it is complete, nothing to recover')
    files = [f for s in STORAGE_SUFFIX.values() for f in sorted(path.glob(f'*{s}'))]
    if len(files) != 1:
        raise RecorderError(f'{path}: expected one .mcap or .db3 file, found '
                            f'{[f.name for f in files] or "none"}')
    src = files[0]
    storage = 'mcap' if src.suffix == '.mcap' else 'sqlite3'
    conns, messages = (_salvage_mcap if storage == 'mcap' else _salvage_sqlite3)(src)
    # rosbags names the storage file after its directory: write into work/<bag name>/.
    work = path / '.recovering'
    writer = open_writer(work / path.name, storage)
    counts = {}
    try:
        targets = []
        for topic, msgtype, offered in conns:
            targets.append(writer.add_connection(topic, msgtype, typestore=bag.typestore(),
                                                 offered_qos_profiles=offered))
            counts[topic] = 0
        for k, timestamp, data in messages:
            writer.write(targets[k], timestamp, data)
            counts[conns[k][0]] += 1
        # The receive clock (custom_data) is written on close only: it is lost with the kill.
        writer.set_custom_data('vsj_record.recovered_from', src.name)
        writer.close()
    except BaseException:
        writer.abort()
        shutil.rmtree(work, ignore_errors=True)
        raise
    new = work / path.name
    src.rename(src.with_name(src.name + '.damaged'))
    for f in new.iterdir():
        f.rename(path / f.name)
    shutil.rmtree(work)
    return counts


# --- command line -------------------------------------------------------------------------------
def _parse(argv):
    parser = argparse.ArgumentParser(
        prog='vsj-record', description='Record the VSJ contract topics into a rosbag2 bag '
        '(rosbags; MCAP or sqlite3). SIGINT/SIGTERM finish the bag.')
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument('-o', '--output', help='bag directory to create (must not exist)')
    mode.add_argument('--recover', metavar='DIR',
                      help='rewrite a bag left by a killed recorder as a complete bag')
    parser.add_argument('--storage', choices=sorted(STORAGES), default='mcap')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='topics to record (default: all contract topics)')
    parser.add_argument('--joints', type=int, default=1, metavar='N',
                        help='the contract topics of N joints (per-joint topics '
                        '/vsj/stiffness_1 ...; default 1)')
    parser.add_argument('--flush-period', type=float, default=FLUSH_PERIOD_S, metavar='S',
                        help='hand data to the OS every S seconds: bounds the SIGKILL loss '
                        f'(default {FLUSH_PERIOD_S})')
    return parser.parse_args(argv)


def main(args=None):
    """Entry point; `args` are the command-line arguments without the program name."""
    argv = sys.argv[1:] if args is None else list(args)
    opts = _parse(remove_ros_args(['vsj-record'] + argv)[1:])
    if opts.recover:
        try:
            counts = recover(opts.recover)
        except RecorderError as exc:
            print(f'vsj-record: {exc}', file=sys.stderr)
            return 2
        print(f'vsj-record: recovered {sum(counts.values())} messages into {opts.recover}')
        return 0
    if opts.flush_period <= 0.0:
        print('vsj-record: --flush-period must be > 0 s', file=sys.stderr)
        return 2
    use_localhost_discovery()
    # Own SIGINT/SIGTERM handlers instead of rclpy's: rclpy's shut the context down at
    # once, before the messages already received could be taken and written. For the same
    # reason the Python executor: EventsExecutor installs its own handlers that do that too
    # (and BagRecorder's batch take makes the Python executor's per-message cost small).
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    drained = 0
    executor = SingleThreadedExecutor()
    try:
        node = BagRecorder(opts.output, opts.storage, opts.topics, opts.flush_period,
                           joints=opts.joints)
        executor.add_node(node)
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        drained = node.drain(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RecorderError as exc:
        print(f'vsj-record: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    if node is not None:
        print(f'vsj-record: {node.total} messages in {node.path} ({drained} taken after the '
              'stop signal)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
