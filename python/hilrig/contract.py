"""What a peer must match besides the messages: the iceoryx2 version, the topics and the service
settings. ``describe()`` gives this package's side in the shape of ``hil contract --json``."""

import importlib.metadata

from . import messages

ICEORYX2 = "0.10.0"

_PUB_SUB = {
    "subscriber_max_buffer_size": 16,
    "subscriber_max_borrowed_samples": 2,
    "max_publishers": 4,
    "max_subscribers": 8,
    "max_nodes": 16,
    "enable_safe_overflow": True,
}
SERVICES = {
    "state": {"history_size": 1, **_PUB_SUB},
    "rotor_cmd": {"history_size": 0, **_PUB_SUB},
    "state_event": {
        "max_notifiers": 4,
        "max_listeners": 8,
        "max_nodes": 16,
        "event_id_max_value": 255,
    },
}
SERVICES["rotor_cmd_event"] = dict(SERVICES["state_event"])
# A model's run (Signals/v1): its outputs travel as the State does (history 1: a controller that
# joins gets the last at once), its inputs as the commands (history 0: an old answer answers
# nothing).
SERVICES["signals"] = dict(SERVICES["state"])
SERVICES["signals_event"] = dict(SERVICES["state_event"])
SERVICES["inputs"] = dict(SERVICES["rotor_cmd"])
SERVICES["inputs_event"] = dict(SERVICES["rotor_cmd_event"])


def topics(run_id: str) -> dict:
    """Every topic of the run ``run_id``: the quadrotor's, and a model's (``model_topics``)."""
    return {
        "state": f"hil/{run_id}/state",
        "state_event": f"hil/{run_id}/state/event",
        "rotor_cmd": f"hil/{run_id}/rotor_cmd",
        "rotor_cmd_event": f"hil/{run_id}/rotor_cmd/event",
        **model_topics(run_id),
    }


def model_topics(run_id: str) -> dict:
    """The topics of a run whose plant is a model (Signals/v1 both ways)."""
    return {
        "signals": f"hil/{run_id}/signals",
        "signals_event": f"hil/{run_id}/signals/event",
        "inputs": f"hil/{run_id}/inputs",
        "inputs_event": f"hil/{run_id}/inputs/event",
    }


class ContractMismatch(Exception):
    """A peer (this process's mirror, its iceoryx2, or the service another made) does not
    match the contract; the message names what."""


def installed_iceoryx2() -> str:
    try:
        return importlib.metadata.version("iceoryx2")
    except importlib.metadata.PackageNotFoundError:
        return "none"


def check_iceoryx2() -> None:
    """Refuses another iceoryx2 than the contract's, before iceoryx2 does so less clearly."""
    have = installed_iceoryx2()
    if have != ICEORYX2:
        raise ContractMismatch(
            f"the contract (`hil contract --json`) is iceoryx2 {ICEORYX2} exactly, and this "
            f"Python has iceoryx2 {have}: `pip install iceoryx2=={ICEORYX2}`"
        )


def describe(
    run_id: str = "default",
    state=messages.State,
    command=messages.RotorCommand,
    signals=messages.Signals,
) -> dict:
    """This side of the contract, in the shape of ``hil contract --json`` (units aside)."""
    return {
        "iceoryx2": ICEORYX2,
        "messages": {
            "State": messages.layout(state),
            "RotorCommand": messages.layout(command),
            "Signals": messages.layout(signals),
        },
        "flags": dict(messages.FLAGS),
        "topics": topics(run_id),
        "services": SERVICES,
    }
