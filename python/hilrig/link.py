"""Joining a run: the node, the two services and their events, opened as the contract says, and
every mismatch (this Python's iceoryx2, a mirror, a service another peer made) refused with a
message that names it."""

import gc
import re

import iceoryx2 as iox2

from . import contract, messages
from .contract import ContractMismatch


def check_mirror(mirror, reference) -> None:
    """Refuses a mirror whose layout is not the contract's, naming the first difference."""
    want, have = messages.layout(reference), messages.layout(mirror)
    if want == have:
        return
    for key in ("type_name", "size", "align"):
        if want[key] != have[key]:
            raise ContractMismatch(
                f"the mirror {mirror.__name__} has {key} {have[key]!r} where the contract "
                f"(`hil contract --json`) has {want[key]!r} for {reference.__name__}"
            )
    for w, h in zip(want["fields"], have["fields"]):
        if w != h:
            raise ContractMismatch(
                f"the mirror {mirror.__name__} has the field {h} where the contract "
                f"(`hil contract --json`) has {w}"
            )
    raise ContractMismatch(
        f"the mirror {mirror.__name__} has {len(have['fields'])} fields, the contract "
        f"(`hil contract --json`) {len(want['fields'])}"
    )


_PAYLOAD = re.compile(
    r'payload: TypeDetail \{\s*variant: \w+,\s*type_name: StaticString<\d+> \{ len: \d+, '
    r'data: "([^"]*)" \},\s*size: (\d+),\s*alignment: (\d+)'
)
_VERSION = re.compile(r"iceoryx2_version: PackageVersion \{\s*major: (\d+),\s*minor: (\d+),\s*patch: (\d+)")


def _offered(t) -> str:
    import ctypes

    return f"`{t.type_name()}`, {ctypes.sizeof(t)} bytes, alignment {ctypes.alignment(t)}"


def _explain(config, name: str, mirror, error: Exception) -> ContractMismatch:
    """What the existing service `name` holds that `mirror` does not, read from the service."""
    held = "another payload type"
    version = None
    try:
        details = iox2.Service.details(
            iox2.ServiceName.new(name),
            config,
            iox2.MessagingPattern.PublishSubscribe,
            iox2.ServiceType.Ipc,
        )
        text = str(details)
        m = _PAYLOAD.search(text)
        if m:
            held = f"`{m.group(1)}`, {m.group(2)} bytes, alignment {m.group(3)}"
        v = _VERSION.search(text)
        if v:
            version = ".".join(v.groups())
    except Exception:  # a service of another iceoryx2 version may not read back
        pass
    if version and version != contract.ICEORYX2:
        return ContractMismatch(
            f"the iceoryx2 service `{name}` was made with iceoryx2 {version}; the contract "
            f"(`hil contract --json`) is iceoryx2 {contract.ICEORYX2}"
        )
    return ContractMismatch(
        f"the iceoryx2 service `{name}` does not match the contract (`hil contract --json`, "
        f"docs/contract.md): it holds {held}, and this process offers {_offered(mirror)} "
        f"(iceoryx2: {error})"
    )


class Link:
    """The controller's end of a run: it takes States and publishes RotorCommands.

    ``settings`` has ``run_id``, ``iox2_prefix`` and ``iox2_root`` (None: iceoryx2's default
    folder). ``state``/``command`` are the mirrors to use; ``check_mirrors=False`` skips this
    package's own layout check, so that iceoryx2's refusal can be seen (a test does).

    The keyword-only arguments make it any end of any run (``ModelLink`` uses them): ``inbox``
    and ``outbox`` are the contract's topic keys it subscribes to and publishes on,
    ``contract_types`` the contract's messages the two mirrors are held to, ``role`` the node's
    name (``hil-<role>-<run-id>``).
    """

    def __init__(
        self,
        settings,
        state=messages.State,
        command=messages.RotorCommand,
        check_mirrors: bool = True,
        *,
        inbox: str = "state",
        outbox: str = "rotor_cmd",
        contract_types=(messages.State, messages.RotorCommand),
        role: str = "controller",
    ):
        contract.check_iceoryx2()
        if check_mirrors:
            check_mirror(state, contract_types[0])
            check_mirror(command, contract_types[1])
        self.state_type, self.command_type = state, command
        self.inbox, self.outbox = inbox, outbox
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        config = iox2.config.global_config()
        config.global_cfg.prefix = iox2.FileName.new(settings.iox2_prefix)
        if settings.iox2_root:
            config.global_cfg.root_path = iox2.Path.new(settings.iox2_root)
        self.config = config
        self.topics = contract.topics(settings.run_id)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"hil-{role}-{settings.run_id}"))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        # The inbox first: once the peer sees our publisher, we already listen.
        self.state_service = self._pub_sub(inbox, state)
        self.subscriber = self.state_service.subscriber_builder().create()
        self.listener = self._event(inbox + "_event").listener_builder().create()
        self.command_service = self._pub_sub(outbox, command)
        self.publisher = self.command_service.publisher_builder().create()
        self.notifier = self._event(outbox + "_event").notifier_builder().create()

    def _pub_sub(self, which: str, mirror):
        name = self.topics[which]
        s = contract.SERVICES[which]
        try:
            return (
                self.node.service_builder(iox2.ServiceName.new(name))
                .publish_subscribe(mirror)
                .max_publishers(s["max_publishers"])
                .max_subscribers(s["max_subscribers"])
                .max_nodes(s["max_nodes"])
                .subscriber_max_buffer_size(s["subscriber_max_buffer_size"])
                .subscriber_max_borrowed_samples(s["subscriber_max_borrowed_samples"])
                .history_size(s["history_size"])
                .enable_safe_overflow(s["enable_safe_overflow"])
                .open_or_create()
            )
        except iox2.PublishSubscribeOpenOrCreateError as e:
            if "IncompatibleTypes" in str(e) or "VersionMismatch" in str(e):
                raise _explain(self.config, name, mirror, e) from None
            raise

    def _event(self, which: str):
        s = contract.SERVICES[which]
        return (
            self.node.service_builder(iox2.ServiceName.new(self.topics[which]))
            .event()
            .max_notifiers(s["max_notifiers"])
            .max_listeners(s["max_listeners"])
            .max_nodes(s["max_nodes"])
            .event_id_max_value(s["event_id_max_value"])
            .open_or_create()
        )

    def plant_present(self) -> bool:
        """Someone publishes on the inbox: the plant, for a controller's link."""
        return self.state_service.dynamic_config.number_of_publishers > 0

    def peer_present(self) -> bool:
        return self.plant_present()

    def close(self) -> None:
        """Leaves the run: the ports first, the node last (iceoryx2 removes what it owned)."""
        for port in ("notifier", "publisher", "listener", "subscriber"):
            p = getattr(self, port, None)
            if p is not None:
                p.delete()
                setattr(self, port, None)
        # Services and the node have no delete(): the last reference going drops them.
        self.state_service = self.command_service = None
        self.node = None
        gc.collect()


class ModelLink(Link):
    """An end of a run whose plant is a model: Signals both ways. The controller (``role``
    "controller", the default) takes the model's outputs on ``signals`` and publishes its
    inputs on ``inputs``; ``role="plant"`` is the other end (a plant, or a test's stand-in for
    one). ``mirror`` is the Signals mirror to use for both."""

    def __init__(
        self,
        settings,
        mirror=messages.Signals,
        check_mirrors: bool = True,
        role: str = "controller",
    ):
        if role not in ("controller", "plant"):
            raise ValueError(f"ModelLink role `{role}`: expected controller or plant")
        inbox, outbox = ("signals", "inputs") if role == "controller" else ("inputs", "signals")
        super().__init__(
            settings,
            mirror,
            mirror,
            check_mirrors,
            inbox=inbox,
            outbox=outbox,
            contract_types=(messages.Signals, messages.Signals),
            role=role,
        )
