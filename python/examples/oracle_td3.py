#!/usr/bin/env python3
"""The TD3 role from the SDK: the shortest-path move towards the visible target.

    python python/examples/oracle_td3.py --run RUN [--seed S] [--noise P]

A stand-in for a learned policy (put your network's forward pass in ``act``): with ``--noise P``
a move is replaced, with probability P, by a random one drawn from the step's own stream.
"""

import argparse

from copilot_agents import DOWN, LEFT, RIGHT, UP, Observation, Td3


class OracleTd3(Td3):
    """Shortest path to the visible target (optionally noisy)."""

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--noise", type=float, default=0.0,
                            help="probability of a random move instead (0..1)")

    def act(self, observation: Observation) -> int:
        rng = self.rng_at(observation.step)
        if rng.random() < self.args.noise:
            return rng.randrange(4)
        (px, py), (tx, ty) = observation.player, observation.target
        dx, dy = tx - px, ty - py
        if abs(dx) >= abs(dy) and dx != 0:
            return RIGHT if dx > 0 else LEFT
        if dy != 0:
            return DOWN if dy > 0 else UP
        return LEFT


if __name__ == "__main__":
    OracleTd3.main()
