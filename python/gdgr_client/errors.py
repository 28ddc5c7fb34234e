"""The exceptions of gdgr-client: one class per refusal, each message saying what and why."""

from __future__ import annotations

from typing import Optional


class GdgrError(Exception):
    """Base class of every gdgr-client error."""


class NotRunningError(GdgrError):
    """No recognizer answered on ``gdgr/<prefix>/recognize`` within the timeout.

    Either no deployment runs with that prefix (start one: ``deploy/gdgr-up --detach -p PREFIX``)
    or its recognizer is down (``gdgr status --prefix PREFIX``)."""

    def __init__(self, prefix: str, timeout: Optional[float], detail: str = "") -> None:
        self.prefix = prefix
        self.timeout = timeout
        when = "" if timeout is None else f" within {timeout:g} s"
        msg = (
            f"no recognizer answered on gdgr/{prefix}/recognize{when}: "
            f"is a deployment running with prefix {prefix!r}? "
            f"(deploy/gdgr-up --detach -p {prefix}; gdgr status --prefix {prefix})"
        )
        super().__init__(msg + (f" [{detail}]" if detail else ""))


class TaskRefused(GdgrError):
    """The task was not started; the subclass says why."""

    def __init__(self, message: str, task_id: Optional[int] = None) -> None:
        self.task_id = task_id
        super().__init__(message if task_id is None else f"task {task_id}: {message}")


class BadDimensions(TaskRefused, ValueError):
    """A goal, state or action has the wrong number of values (goal 2, state 4, action 2)."""


class NotFinite(TaskRefused, ValueError):
    """A goal, state or action holds NaN or an infinity."""


class TooFewGoals(TaskRefused, ValueError):
    """Fewer than 2 candidate goals: there is nothing to recognise."""


class TooManyGoals(TaskRefused, ValueError):
    """More than 32 candidate goals (the wire format's limit)."""


class DuplicateGoals(TaskRefused, ValueError):
    """Two goals are the same point (closer than 1 mm): the posterior would split between them."""

    def __init__(self, first: int, second: int, goal: object, task_id: Optional[int] = None):
        self.first = first
        self.second = second
        super().__init__(
            f"goals[{second}] = {goal} repeats goals[{first}] (closer than 1 mm); list each goal once",
            task_id,
        )


class GoalInWall(TaskRefused, ValueError):
    """The recognizer refused a goal outside the free cells of the map (in a wall or outside)."""


class UnknownMap(TaskRefused, ValueError):
    """No shipped policy was trained on this map, so the recognizer would refuse its domain."""


class WrongDomain(TaskRefused):
    """The recognizer's policies were trained for another domain (map or dynamics)."""


class UnknownPolicy(TaskRefused):
    """A policy id of the task is not exported in the deployment's store."""


class DuplicateTask(TaskRefused):
    """The recognizer runs or ran a task with this id already; nothing new started."""


class BadAgentName(TaskRefused, ValueError):
    """The agent name is not 1 to 64 ASCII letters, digits, '-', '_' or '.'."""


class UnknownTask(GdgrError):
    """The task is not running: never started, already ended, or ended by the recognizer."""


class BadObservation(GdgrError, ValueError):
    """An observation the recognizer would skip (wrong width, not finite, step going back)."""


class FeedError(GdgrError):
    """The recognizer stopped taking observations (it is gone, or the feed is stuck)."""


class PosteriorTimeout(GdgrError, TimeoutError):
    """No (new, or final) posterior arrived within the timeout."""
