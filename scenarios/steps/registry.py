"""The step table: one class per `[[steps]] action`, registered with @register.

A step class carries everything about its action: its keys (TOML schema) and their checks
(`check`), what it needs earlier in the timeline (`needs`, `silent`, `on_timeline`), how it is
flown against the ground station (`run`, a generator that yields once per control tick) and
its row of the README's step table (`doc_keys`, `doc`). schema.py parses with STEPS, the
runner's Client runs with it, scenarios.readme renders the table from it.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from sitl.strict_toml import Table

from ..keys import Keys, ScenarioError, read_keys

if TYPE_CHECKING:
    from ..client import Client
    from ..schema import Step

Ticks = Generator[None, None, None]  # a step: yields once per control tick


class StepFailed(Exception):
    """A step could not be done (refused, timed out): the scenario fails with this reason."""


@dataclass
class Timeline:
    """What the cross-step checks know at step `index` of a scenario being loaded."""

    source: str
    params: tuple[tuple[str, Any], ...]  # [vehicle] params
    steps: tuple[Step, ...]
    index: int = 0
    state: dict[str, Any] = field(default_factory=dict)  # what steps note for later ones (e.g. the cut link)

    def fail(self, st: Step, what: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {st.where}.action: {what}")

    def param(self, name: str, before: bool = True) -> Any:
        """The last value the scenario gives parameter `name` ([vehicle] params, then set_param
        steps; only those before this step if `before`); None if it never sets it."""
        return param_value(self.params, self.steps, name, self.index if before else None)


def param_value(params: tuple, steps: tuple, name: str, before: int | None = None) -> Any:
    value = dict(params).get(name)
    for i, st in enumerate(steps):
        if before is not None and i >= before:
            break
        if st.action == "set_param" and st.get("name") == name:
            value = st.get("value")
    return value


class StepKind:
    """One step action. Subclasses set the class attributes and override what they need."""

    action: ClassVar[str]
    keys: ClassVar[Keys] = {}
    doc_keys: ClassVar[str] = ""  # README: the keys column
    doc: ClassVar[str] = ""  # README: the MAVLink column
    row_with: ClassVar[str] = ""  # README: share the row of this earlier action ('arm' / 'disarm')
    silent: ClassVar[bool] = False  # sends nothing to the vehicle (may come before wait_ready)
    needs: ClassVar[tuple[tuple[str, ...], str] | None] = None  # (an earlier step, one of them; why)

    def parse(self, t: Table, base: Path | None) -> dict[str, Any]:
        """The step's arguments from its table, checked; `base` is the scenario file's folder."""
        a = self.read(t, base)
        t.done()
        a = self.check(t, a, base)
        for key in ("timeout_s", "s"):
            if key in a and a[key] is not None and a[key] < 0:
                raise t.fail(key, f"expected a duration >= 0 s, got {a[key]!r}")
        return a

    def read(self, t: Table, base: Path | None) -> dict[str, Any]:
        return read_keys(t, self.keys)

    def check(self, t: Table, a: dict[str, Any], base: Path | None) -> dict[str, Any]:
        """Checks across the step's keys; may return resolved values (same keys, same order)."""
        return a

    def on_timeline(self, tl: Timeline, st: Step) -> None:
        """Refuse the step where it stands in the timeline (raise tl.fail(...))."""

    def run(self, client: Client, step: Step) -> Ticks:
        raise NotImplementedError
        yield


STEPS: dict[str, StepKind] = {}


def register(cls: type[StepKind]) -> type[StepKind]:
    """Class decorator: add the step action to STEPS (README and error messages list them in this order)."""
    if cls.action in STEPS:
        raise ValueError(f"step {cls.action!r} registered twice")
    STEPS[cls.action] = cls()
    return cls
