"""A foreign peer with its own, wrong, mirror of the State (not hilrig): it makes the State
service of the run with iceoryx2 itself, as a controller of another rig would, and stays until
its stdin closes. `hil plant` must then refuse the service, naming the mismatch.

    HIL_RUN_ID=r HIL_IOX2_PREFIX=p_ HIL_IOX2_ROOT=/tmp/x/ python mismatched_peer.py
"""

import ctypes
import gc
import os
import sys

import iceoryx2 as iox2


class OldState(ctypes.Structure):
    """A State of an older rig: no `step`, so 168 bytes, and another version in its name."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("session", ctypes.c_uint64),
        ("sim_time", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("x", ctypes.c_double * 12),
        ("omega", ctypes.c_double * 4),
    ]

    @staticmethod
    def type_name():
        return "hil::State/v0"


iox2.set_log_level(iox2.LogLevel.Error)
config = iox2.config.global_config()
config.global_cfg.prefix = iox2.FileName.new(os.environ["HIL_IOX2_PREFIX"])
config.global_cfg.root_path = iox2.Path.new(os.environ["HIL_IOX2_ROOT"])
node = (
    iox2.NodeBuilder.new()
    .config(config)
    .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
    .create(iox2.ServiceType.Ipc)
)
name = f"hil/{os.environ['HIL_RUN_ID']}/state"
service = (
    node.service_builder(iox2.ServiceName.new(name))
    .publish_subscribe(OldState)
    .max_publishers(4)
    .max_subscribers(8)
    .max_nodes(16)
    .subscriber_max_buffer_size(16)
    .history_size(1)
    .open_or_create()
)
publisher = service.publisher_builder().create()
print("ready", flush=True)
sys.stdin.read()
# Leave as iceoryx2 wants: the port, then the service and the node (their last reference).
publisher.delete()
del service, node
gc.collect()
