"""How often a plain rclpy subscriber fails its Ctrl-C under load (docs/performance.md,
"Observers beside the loop").

    .venv/bin/python scripts/sigint_race.py [--stops 60] [--rate 5000] [--busy 2]

A publisher sends JointState at `--rate` [Hz] beside `--busy` busy loops; a subscriber is
started, interrupted with SIGINT after 1-1.5 s, `--stops` times, in two forms:
- `rclpy`: demo_nodes_py's shape, rclpy.init() with rclpy's signal handlers, rclpy.spin,
  KeyboardInterrupt and ExternalShutdownException caught;
- `flag`: rt_run's plain observer, SIGINT sets a flag the spin_once loop reads (rclpy's
  handlers off).
Printed per form: the stops that exited 0, and those that raised "Unable to convert call
argument" out of take_message (a KeyboardInterrupt landing inside the C++ take).
"""
import argparse
import os
import random
import signal
import subprocess
import sys
import time

from vsj_bringup.rt_run import PLAIN_SUBSCRIBER

_RCLPY = '''
import json, sys
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('vsj_plain_observer')
count = [0]
node.create_subscription(JointState, sys.argv[1], lambda m: count.__setitem__(0, count[0] + 1), 10)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print(json.dumps({'states': count[0]}), flush=True)
'''

_PUBLISHER = '''
import signal, sys
import rclpy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
stop = []
signal.signal(signal.SIGINT, lambda signum, frame: stop.append(signum))
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node('vsj_sigint_race_publisher')
pub = node.create_publisher(JointState, sys.argv[1], 10)
msg = JointState(position=[0.0] * 5, velocity=[0.0] * 5)
node.create_timer(1.0 / float(sys.argv[2]), lambda: pub.publish(msg))
while not stop:
    rclpy.spin_once(node, timeout_sec=0.1)
'''

TOPIC = '/vsj_sigint_race/joint_states'


def stops(script, n):
    """(exited 0, raised out of take_message, other) over `n` SIGINT stops of `script`."""
    clean = take = other = 0
    for _ in range(n):
        proc = subprocess.Popen([sys.executable, '-c', script, TOPIC], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(1.0 + 0.5 * random.random())
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        if proc.returncode == 0:
            clean += 1
        elif 'Unable to convert call argument' in err:
            take += 1
        else:
            other += 1
            print(err[-400:], file=sys.stderr)
    return clean, take, other


def main(args=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--stops', type=int, default=60, help='SIGINT stops per form')
    ap.add_argument('--rate', type=float, default=5000.0, help='publisher rate [Hz]')
    ap.add_argument('--busy', type=int, default=2, help='busy loops beside')
    ap.add_argument('--forms', default='rclpy,flag', help='comma-separated: rclpy, flag')
    opts = ap.parse_args(args)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    helpers = [subprocess.Popen([sys.executable, '-c', _PUBLISHER, TOPIC, str(opts.rate)])]
    helpers += [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                for _ in range(opts.busy)]
    try:
        for form in opts.forms.split(','):
            script = {'rclpy': _RCLPY, 'flag': PLAIN_SUBSCRIBER}[form]
            clean, take, other = stops(script, opts.stops)
            print(f'{form}: {clean} of {opts.stops} stops exited 0, {take} raised out of '
                  f'take_message, {other} other', flush=True)
    finally:
        for proc in helpers:
            proc.send_signal(signal.SIGINT if proc is helpers[0] else signal.SIGKILL)
            proc.wait()


if __name__ == '__main__':
    main()
