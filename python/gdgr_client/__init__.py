"""gdgr-client: a Python client of a live gdgr deployment.

Start a recognition task with its candidate goals, stream the observed agent's states (and
actions) into ``gdgr/<prefix>/feed/<task>``, and read the recognizer's posterior over the goals
from ``gdgr/<prefix>/posterior/<task>``, all over iceoryx2 shared memory (``docs/WIRE.md``)::

    import gdgr_client
    with gdgr_client.connect("default") as client:
        with client.start_task([(1.5, 1.5), (8.5, 8.5)]) as task:
            task.observe([1.0, 1.0, 0.0, 0.0], [0.5, 0.5])
            print(task.wait_posterior(5.0))
            task.end([1.2, 1.2, 0.1, 0.1])
            print(task.wait_final(10.0).goal)
"""

from .client import (
    ANSWER_SPIN,
    DEFAULT_TIMEOUT,
    Client,
    Posterior,
    Task,
    check_goals,
    connect,
    domain_hash,
)
from .errors import (
    BadAgentName,
    BadDimensions,
    BadObservation,
    DuplicateGoals,
    DuplicateTask,
    FeedError,
    GdgrError,
    GoalInWall,
    NotFinite,
    NotRunningError,
    PosteriorTimeout,
    TaskRefused,
    TooFewGoals,
    TooManyGoals,
    UnknownMap,
    UnknownPolicy,
    UnknownTask,
    WrongDomain,
)

__version__ = "0.1.0"

__all__ = [
    "ANSWER_SPIN",
    "DEFAULT_TIMEOUT",
    "Client",
    "Posterior",
    "Task",
    "check_goals",
    "connect",
    "domain_hash",
    "BadAgentName",
    "BadDimensions",
    "BadObservation",
    "DuplicateGoals",
    "DuplicateTask",
    "FeedError",
    "GdgrError",
    "GoalInWall",
    "NotFinite",
    "NotRunningError",
    "PosteriorTimeout",
    "TaskRefused",
    "TooFewGoals",
    "TooManyGoals",
    "UnknownMap",
    "UnknownPolicy",
    "UnknownTask",
    "WrongDomain",
]
