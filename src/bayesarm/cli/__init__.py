"""Command line: ``bayesarm calibrate|compare|identify|validate|init`` (:mod:`~bayesarm.cli.parser`
for the arguments, :mod:`~bayesarm.cli.commands` for what they run)."""

from bayesarm.cli.commands import main

__all__ = ["main"]
