"""What every pfh_ros node shares: the main() idiom, parameters declared from the core's
schemas with their defaults from ``config/``, and the pieces of rclpy more than one node uses.

A node's parameters are declared once, from :class:`~pfh_ros.config.ParamSpec` tables that the
core also validates against (list parameters included); their default values come from the
node's installed YAML in ``config/``, and ``--ros-args --params-file`` overrides them as usual.
Beside them: :class:`NotSpun`, the callback group of subscriptions a node's own thread takes
from, and :func:`drain`, which takes their messages (the one place that touches rclpy's
subscription handles) in a :class:`Receiver`, a node's receive thread, or after a
:class:`Waiter`'s wait for them;
:func:`undeclared_overrides`, the parameters given to a node that it does not declare;
:func:`message_class`, a message type's Python class from its name; and :func:`adapted_qos`,
rosbag2's rule for a QoS that matches every publisher of a topic.
"""

from __future__ import annotations

import gc
import importlib
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.task import Future

from pfh_ros.config import ConfigError, ParamSpec, package_parameters
from pfh_ros.nodes import stopping
from pfh_ros.settings import Settings

S = TypeVar("S", bound=Settings)

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
}
_ARRAY_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    int: ParameterType.PARAMETER_INTEGER_ARRAY,
    bool: ParameterType.PARAMETER_BOOL_ARRAY,
    str: ParameterType.PARAMETER_STRING_ARRAY,
}


def config_defaults(node: Node, file_name: str) -> dict[str, Any]:
    """The flat (dotted) parameter values that the installed ``config/<file_name>`` gives
    ``node`` by its name, read as rcl reads it (:func:`~pfh_ros.config.package_parameters`)."""
    return package_parameters(file_name, node.get_fully_qualified_name())


def descriptor(spec: ParamSpec, name: str | None = None) -> ParameterDescriptor:
    """A ROS parameter descriptor for a spec: type, description with unit and range, and
    the range itself where ROS can express it (rclpy then enforces it; for a list parameter
    the spec checks each element instead)."""
    text = (
        spec.description
        + (f" [{spec.unit}]" if spec.unit else "")
        + f"; allowed: {spec.range_text()}"
    )
    kind = _ARRAY_TYPES[spec.item] if spec.kind is list else _TYPES[spec.kind]
    d = ParameterDescriptor(name=name or spec.name, type=kind, description=text)
    if spec.kind in (float, int) and spec.minimum is not None and spec.maximum is not None:
        if spec.kind is float:
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0
                )
            ]
        else:
            d.integer_range = [
                IntegerRange(from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)
            ]
    return d


def declare_from_specs(
    node: Node, specs: Mapping[str, ParamSpec], defaults: Mapping[str, Any], prefix: str = ""
) -> dict[str, Any]:
    """Declare ``prefix + name`` for every spec with its default from ``defaults`` (the
    node's config file; a spec without a default there is a ConfigError). Returns the
    values in force after overrides, keyed by spec name, each checked against its spec."""
    values: dict[str, Any] = {}
    for name, spec in specs.items():
        full = prefix + name
        if full not in defaults:
            raise ConfigError(full, "no default in the node's config file")
        if node.has_parameter(full):  # declared from its override (see undeclared_overrides)
            node.undeclare_parameter(full)
        value = node.declare_parameter(full, defaults[full], descriptor(spec, full)).value
        values[name] = spec.check(value, full)
    return values


#: The parameters rclpy declares on every node itself.
RCLPY_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


def undeclared_overrides(node: Node, declared: Iterable[str]) -> dict[str, Any]:
    """The parameters given to ``node`` (``--params-file``, ``-p``) that are neither in
    ``declared`` nor rclpy's own: typos that rclpy would silently ignore. ``node`` is built
    with ``automatically_declare_parameters_from_overrides=True``, so that its overrides are
    parameters read through the public API (:func:`declare_from_specs` declares them again
    with their specs)."""
    known = set(declared) | RCLPY_PARAMETERS
    return {
        name: parameter.value
        for name, parameter in node.get_parameters_by_prefix("").items()
        if name not in known
    }


def declare_settings(
    node: Node, settings: type[S], defaults: Mapping[str, Any], prefix: str = ""
) -> S:
    """Declare every field of a settings class as ``prefix + name`` (:func:`declare_from_specs`)
    and return the values in force, checked as a whole (:meth:`Settings.from_mapping`)."""
    return settings.from_mapping(
        declare_from_specs(node, settings.specs(), defaults, prefix), prefix
    )


#: A report of progress in simulated time (recorder_node's ~/recorded_until, which
#: actuator_node's clock.followers take): only the latest matters, and it reaches a late
#: subscriber too.
PROGRESS_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)

#: When a node stops: how long its reliable subscribers may take, in all, to acknowledge
#: what it published last (well inside launch's 5 s between SIGINT and SIGTERM).
ACK_TIMEOUT = 1.0


def wait_for_acks(publishers: Iterable[Any], timeout: float = ACK_TIMEOUT) -> None:
    """Until the reliable subscribers of ``publishers`` have acknowledged every message they
    published (at most ``timeout`` s in all): a node that exits at once takes what is still
    in flight with it, and a recorder stopped after it would miss the last messages."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    for publisher in publishers:
        left = max(0.0, deadline - time.monotonic())
        publisher.wait_for_all_acked(Duration(nanoseconds=round(left * 1e9)))


class NotSpun(CallbackGroup):
    """A callback group that the executor never runs, so it leaves its subscriptions out of
    its wait set: the node's own thread takes their messages, all that are queued at once,
    where an executor hands over one per wake-up."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class SubscriptionClosed(Exception):
    """The subscription or its context is gone: the node is shutting down."""


def drain(subscription: Subscription, take: Callable[[Any, dict[str, Any]], object]) -> int:
    """Take every message queued on ``subscription`` (of a :class:`NotSpun` group), oldest
    first, and hand each to ``take`` with its message info (``received_timestamp``,
    ``source_timestamp``, ``publication_sequence_number``...): the CDR bytes if the
    subscription is raw, else the message. Returns how many were taken; an exception of
    ``take`` ends the drain. Raises :class:`SubscriptionClosed` once the subscription or the
    context is gone."""
    handle = subscription.handle
    msg_type, raw = subscription.msg_type, subscription.raw
    taken = 0
    try:
        with handle:
            while (got := handle.take_message(msg_type, raw)) is not None:
                taken += 1
                take(*got)
    except (InvalidHandle, _rclpy.RCLError) as exc:
        raise SubscriptionClosed(str(exc)) from None
    return taken


def trigger(guard: GuardCondition) -> bool:
    """Trigger ``guard`` (from any thread); False if it or its context is gone."""
    try:
        guard.trigger()
    except (InvalidHandle, _rclpy.RCLError):
        return False
    return True


class Waiter:
    """A node thread's wait for messages on ``subscriptions`` (of a :class:`NotSpun` group)
    or for :meth:`wake` from another thread: an rcl wait set over them and a guard condition
    of its own, which the executor never sees (actuator_node's simulated clock waits in one
    for the controller's answer, once per sample in lockstep: the wait enters the handles
    without contextlib, whose ExitStack cost as much as the wait itself)."""

    def __init__(self, context: Context, subscriptions: Sequence[Subscription]):
        self._subscriptions = list(subscriptions)
        self._guard = _rclpy.GuardCondition(context.handle)
        self._wait_set = _rclpy.WaitSet(len(self._subscriptions), 1, 0, 0, 0, 0, context.handle)

    def wait(self, timeout_ns: int, messages: bool = True) -> list[Subscription]:
        """Until a message is queued on a subscription (if ``messages``), :meth:`wake` is
        called, or ``timeout_ns`` has passed; returns the subscriptions with messages queued
        (those a :func:`drain` may find something on; none if not ``messages``). Raises
        :class:`SubscriptionClosed` once a subscription or the context is gone."""
        subscriptions = self._subscriptions if messages else []
        wait_set = self._wait_set
        entered = []
        try:
            try:
                for subscription in subscriptions:
                    handle = subscription.handle
                    handle.__enter__()
                    entered.append(handle)
                self._guard.__enter__()
                entered.append(self._guard)
                wait_set.clear_entities()
                for handle in entered[:-1]:
                    wait_set.add_subscription(handle)
                wait_set.add_guard_condition(self._guard)
                wait_set.wait(timeout_ns)
                return [
                    s for i, s in enumerate(subscriptions) if wait_set.is_ready("subscription", i)
                ]
            finally:
                for handle in reversed(entered):
                    handle.__exit__(None, None, None)
        except (InvalidHandle, _rclpy.RCLError) as exc:
            raise SubscriptionClosed(str(exc)) from None

    def wake(self) -> bool:
        """End a :meth:`wait` (from any thread); False if the guard or its context is gone."""
        try:
            self._guard.trigger_guard_condition()
        except (InvalidHandle, _rclpy.RCLError):
            return False
        return True


#: The settings of a receive thread (:func:`receive`), for a node's specs.
POLL_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec(
            "poll_period",
            float,
            "sleep of the receive thread when all queues are empty",
            "s",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=0.1,
        ),
        ParamSpec(
            "idle_poll_period",
            float,
            "longest sleep of the receive thread: its sleep doubles "
            "from poll_period up to this while nothing arrives",
            "s",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=1.0,
        ),
    )
}


class Receiver:
    """A node's receive thread: the node makes the subscriptions it takes from in
    :attr:`group` (never run by the executor); from :meth:`start` to :meth:`stop` the thread
    calls ``take_all()`` (how many messages it took, by :func:`drain`) again at once while it
    takes some, else sleeps ``poll_period``, doubling up to ``idle_poll_period`` while nothing
    arrives. An executor hands over one message per wake-up and falls behind at 10 kHz; this
    takes every queue empty per pass. With ``last_take``, :meth:`stop` lets the thread take
    once more what arrived while it slept. A :class:`SubscriptionClosed` ends the thread; any
    other error is logged to ``logger`` and asks for the node's shutdown (a node that no longer
    receives must not look as if it did; a recorder then finishes its bag)."""

    def __init__(
        self,
        name: str,
        take_all: Callable[[], int],
        poll_period: float,
        idle_poll_period: float,
        logger: Any,
        last_take: bool = False,
    ):
        self.group = NotSpun()
        self._name = name
        self._logger = logger
        self._take_all = take_all
        self._periods = poll_period, max(poll_period, idle_poll_period)
        self._last_take = last_take
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """End the thread (after its last take) and wait for it."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _run(self) -> None:
        fast, slow = self._periods
        sleep = fast
        try:
            while not self._stop.is_set():
                if self._take_all():
                    sleep = fast
                else:
                    time.sleep(sleep)
                    sleep = min(2.0 * sleep, slow)
            if self._last_take:
                self._take_all()
        except SubscriptionClosed:  # shutting down: nothing more to take
            self._stop.set()
        except Exception as error:  # any failure ends receiving, said once
            self._stop.set()
            self._logger.error(f"{self._name}: receiving failed ({error!r}); shutting down")
            stopping.request(f"{self._name} failed")


def message_class(type_name: str) -> type:
    """The Python class of a ROS message type ``pkg/msg/Name`` (what rosidl_runtime_py's
    ``get_message`` does; that package is not among the pinned wheels). Raises ImportError,
    AttributeError or ValueError for a type that is not installed or not of that form."""
    package, namespace, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{namespace}"), name)


def adapted_qos(
    offers: Sequence[QoSProfile], depth: int, reliable_without_offers: bool = False
) -> QoSProfile:
    """rosbag2's ``adapt_request_to_offers``: reliable only if every offered profile is,
    transient local only if every one is, so that one endpoint matches all of them; keep last
    ``depth``. Without offers: volatile, and reliable as ``reliable_without_offers`` says (a
    subscription best effort, to match any publisher that comes; a player's publisher
    reliable, the ROS default)."""
    if offers:
        reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offers)
        latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offers)
    else:
        reliable, latched = reliable_without_offers, False
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def run(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Start a node the way ROS users expect and stop it the way supervisors ask.

    SIGINT, SIGTERM and SIGHUP are taken over from rclpy (:mod:`pfh_ros.nodes.stopping`): from
    here on the first one asks for a shutdown and the others are ignored. The executor spins
    until a shutdown is asked for (or the context is shut down); then the node's
    ``destroy_node()`` stops its threads and finishes its work, once, while the context is
    still valid, and the status is the node's ``exit_status`` if it has one (actuator_node's
    is 1 once its loop died), else 0. A signal before the node is built (during
    ``rclpy.init``) ends the process without building it. The objects of the imports
    and of the node are frozen out of the garbage collector (they live until the exit): its
    passes skip them, and so does the interpreter's exit, which otherwise takes seconds for
    scipy's and numba's modules on a busy machine (1.1 s against 0.15 s measured here), time a
    supervisor counts towards its escalation.

    A bad parameter while the node is built (our validation, or rclpy's type and range checks)
    or a parameter file that rcl cannot parse ends with status 2 and one line on stderr naming
    it, without a traceback.
    """
    stopping.catch(deferred=True)
    gc.freeze()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    node = None
    try:
        executor = SingleThreadedExecutor()
        if stopping.reason() is None:
            try:
                node = node_factory()
            except (ConfigError, ValueError, ParameterException) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            executor.add_node(node)
            gc.freeze()
        requested = Future()
        stopping.when_requested(lambda: requested.set_result(True))
        executor.spin_until_future_complete(requested)
    except ExternalShutdownException:
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            if stopping.reason() is not None and node.context.ok():
                node.get_logger().info(f"{stopping.reason()}: shutting down")
            node.destroy_node()
        rclpy.try_shutdown()
    return getattr(node, "exit_status", 0)
