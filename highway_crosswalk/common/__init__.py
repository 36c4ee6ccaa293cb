"""Plumbing shared by the layers above the environment: argument checks, atomic files, run
directories, Ctrl-C at safe points and the figures' colours. Imports the environment layer only."""
