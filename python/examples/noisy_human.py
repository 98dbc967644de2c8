#!/usr/bin/env python3
"""The human role (on states) from the SDK: a simulated decoder of the intended move.

    python python/examples/noisy_human.py --run RUN [--seed S] [--accuracy A]

The human intends the shortest-path move towards the target it sees (the invisible one when
present); its "decoder" reports that move with probability A and a random other one otherwise,
with a posterior peaked on the reported move. One model: both HumanFrame slots carry it.
"""

import argparse

from copilot_agents import DOWN, LEFT, RIGHT, UP, Command, Human, State


def towards(player, target) -> int:
    (px, py), (tx, ty) = player, target
    dx, dy = tx - px, ty - py
    if abs(dx) >= abs(dy) and dx != 0:
        return RIGHT if dx > 0 else LEFT
    if dy != 0:
        return DOWN if dy > 0 else UP
    return LEFT


class NoisyHuman(Human):
    """Intended move, decoded with a given accuracy."""

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--accuracy", type=float, default=0.8)

    def decide(self, state: State) -> Command:
        intent = towards(state.player, state.invisible or state.target)
        rng = self.rng_at(state.step)
        move = intent if rng.random() < self.args.accuracy else rng.choice(
            [m for m in range(4) if m != intent])
        p = [0.1] * 4
        p[move] = 0.7
        return Command.from_posterior(p, gives_input=state.invisible is not None, intent=intent)


if __name__ == "__main__":
    NoisyHuman.main()
