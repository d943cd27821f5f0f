"""``inpipe operate``'s terminal console (textual): keys for the operator's actions, a
live view refreshed at 10 Hz, the messages (refusals, acknowledgements, faults).

The host node runs on its own thread and command period (:class:`hil.operate.HostLoop`);
the console only queues actions (:meth:`hil.operate.OperatorHost.submit`) and reads
snapshots, so drawing the screen never delays a command.
"""

from __future__ import annotations

import gc
import time
from dataclasses import replace
from typing import ClassVar

from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.css.query import NoMatches
from textual.timer import Timer
from textual.widgets import Footer, Header, Input, Log, Static

from hil.operate import ConsoleParts, FrameRates, HostLoop, status_text
from hil.runners.drivers import realtime_scheduling

#: The live view's refresh period (s): 10 Hz.
REFRESH_S = 0.1
#: SCHED_FIFO priority of the screen's thread, under the nodes' (10) where granted.
UI_PRIORITY = 5


class OperatorConsole(App[int]):
    """The operator's console. Keys: a ARM, space DISARM (always, even while typing),
    up/down speed, s stop, r reverse, c clear and re-arm, g go to a distance, b back
    out, q quit (DISARM first)."""

    TITLE = "inpipe operate"
    AUTO_FOCUS = None
    CSS = """
    #status { height: auto; border: round $accent; padding: 0 1; }
    #messages { height: 1fr; border: round $panel; }
    #goto { dock: bottom; margin-bottom: 1; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("space", "disarm", "DISARM", priority=True),
        Binding("a", "arm", "ARM"),
        Binding("up", "faster", "faster"),
        Binding("down", "slower", "slower"),
        Binding("s", "stop", "stop"),
        Binding("r", "reverse", "reverse"),
        Binding("c", "clear", "clear+re-arm"),
        Binding("g", "goto", "go to"),
        Binding("b", "back_out", "back out"),
        Binding("q", "quit_console", "quit"),
    ]

    def __init__(self, parts: ConsoleParts, realtime: bool = True) -> None:
        super().__init__()
        self.parts = parts
        #: Give the screen's thread real-time scheduling (a process of its own only).
        self.realtime = realtime
        self.host = parts.host
        self.loop = HostLoop(parts.host, parts.bus)
        self.rates = FrameRates(parts.host)
        #: Refreshes of the live view so far (the tests count them).
        self.refreshes = 0
        #: The host (and the simulated robot) have been started.
        self.started = False
        self._timer: Timer | None = None

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static("waiting for the robot...", id="status", markup=False)
        yield Log(id="messages")
        yield Input(placeholder="go to: distance along the pipe in mm, then Enter "
                                "(g to type, Esc to leave)", id="goto")
        yield Footer()

    def on_mount(self) -> None:
        # the objects of the set-up (DBC, network, widgets) out of the collector's way:
        # a full collection of them holds the interpreter lock for ~0.1 s, longer than
        # the firmware may go without a step (OVERRUN) or the host without a command
        gc.collect()
        gc.freeze()
        # the screen's thread shares the interpreter lock with the nodes' real-time
        # threads: preempted by the machine's other work while it holds the lock, it
        # would stall them (priority inversion); below them, it is not preempted by
        # ordinary processes either
        if self.realtime:
            realtime_scheduling(priority=UI_PRIORITY)
        self._timer = self.set_interval(REFRESH_S, self.refresh_view)
        # the nodes start once the screen is styled and drawn (the first layout holds the
        # interpreter lock for a fraction of a second)
        self.call_after_refresh(self._start_nodes)

    def _start_nodes(self) -> None:
        if self.parts.robot is not None:
            self.parts.robot.start()
        self.loop.start()
        self.started = True

    def refresh_view(self) -> None:
        try:
            status = self.query_one("#status", Static)
            log = self.query_one("#messages", Log)
        except NoMatches:  # the screen is going (quit)
            return
        telemetry = replace(self.host.telemetry(),
                            frame_rates=self.rates.update(time.monotonic()))
        status.update(status_text(telemetry, self.parts.network))
        while self.host.messages:
            log.write_line(self.host.messages.popleft())
        self.refreshes += 1

    def status(self) -> str:
        """The live view's text as now on screen."""
        return str(self.query_one("#status", Static).content)

    def message_lines(self) -> list[str]:
        return [str(line) for line in self.query_one("#messages", Log).lines]

    # -- the keys ----------------------------------------------------------------------
    def action_arm(self) -> None:
        self.host.submit("arm")

    def action_disarm(self) -> None:
        self.host.submit("disarm")

    def action_faster(self) -> None:
        self.host.submit("faster")

    def action_slower(self) -> None:
        self.host.submit("slower")

    def action_stop(self) -> None:
        self.host.submit("stop")

    def action_reverse(self) -> None:
        self.host.submit("reverse")

    def action_clear(self) -> None:
        self.host.submit("clear")

    def action_back_out(self) -> None:
        self.host.submit("back_out")

    def action_goto(self) -> None:
        self.query_one("#goto", Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        text = event.value.strip()
        event.input.value = ""
        self.set_focus(None)
        try:
            value = float(text)
        except ValueError:
            self.host.say(f"go to refused: not a distance in mm: {text!r}")
            return
        if not value >= 0.0 or value == float("inf"):
            self.host.say(f"go to refused: a distance must be >= 0 mm, got {text!r}")
            return
        self.host.submit("goto", value)

    def on_key(self, event: object) -> None:
        key = getattr(event, "key", None)
        if key == "escape":
            self.set_focus(None)

    async def action_quit_console(self) -> None:
        self.host.submit("disarm")
        time.sleep(3 * self.host.period_s)  # a few DISARM periods before the host goes
        self.exit(0)

    def on_unmount(self) -> None:
        if self._timer is not None:
            self._timer.stop()
        if not self.started:
            self.parts.bus.shutdown()
            return
        self.loop.stop()
        if self.parts.robot is not None:
            self.parts.robot.stop()
        self.parts.bus.shutdown()
