#!/usr/bin/env python3
"""The blocker role from the SDK: a seeded random risk per move, 1 for a move into a wall.

    python python/examples/random_blocker.py --run RUN [--seed S] [--threshold T]

The simplest blocker that still guards: walls are always vetoed, every other move gets a risk
drawn from the step's own stream (a restarted blocker draws the same), vetoed when at or above
the threshold.
"""

import argparse

from copilot_agents import DOWN, LEFT, RIGHT, UP, Blocker, Observation

STEP = {LEFT: (-1, 0), RIGHT: (1, 0), UP: (0, -1), DOWN: (0, 1)}


class RandomBlocker(Blocker):
    """Random risk, walls certain."""

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--threshold", type=float, default=0.9,
                            help="veto a move whose risk is at or above this (default 0.9)")

    def setup(self) -> None:
        self.THRESHOLD = self.args.threshold

    def risk(self, observation: Observation, move: int) -> float:
        dx, dy = STEP[move]
        x, y = observation.player[0] + dx, observation.player[1] + dy
        if not (0 <= x < observation.size and 0 <= y < observation.size):
            return 1.0
        # One stream per (step, move): the answer depends on the seed, step and input alone.
        return self.rng_at(observation.step * 4 + move).random() * 0.5


if __name__ == "__main__":
    RandomBlocker.main()
