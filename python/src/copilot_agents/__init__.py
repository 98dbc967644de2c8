"""copilot_agents: write a role of a copilot run in Python (docs/PROTOCOL.md).

Subclass one of :class:`Human`, :class:`OnlineHuman`, :class:`Td3`, :class:`Blocker`, write
its one method and call ``YourClass.main()``; ``copilot run --human-cmd "python you.py --run
{run}"`` (or ``--td3-cmd``, ``--blocker-cmd``) runs it in place of the shipped role.
"""

from . import checks, frames, ipc
from .checks import run_id
from .frames import DOWN, LEFT, MOVES, RIGHT, UP
from .online import EegBlock, OnlineHuman, source_ns
from .roles import Agent, Blocker, Command, Human, Observation, State, Td3

__version__ = "0.1.0"

__all__ = ["Agent", "Blocker", "Command", "EegBlock", "Human", "Observation", "OnlineHuman",
           "State", "Td3", "checks", "frames", "ipc", "run_id", "source_ns", "LEFT", "RIGHT",
           "UP", "DOWN", "MOVES"]
