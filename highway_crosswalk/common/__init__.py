"""Plumbing shared by the layers above the environment: argument checks, atomic files, run
directories and Ctrl-C at safe points. Imports the environment layer only."""
