"""Trajectories: Minari datasets of expert and baseline runs, the checked loader LogReg-IRL
reads, and the generation stage (the ``Trajectory`` schema itself is ``comfort_irl.rollout``'s).

- ``generate.GenerateConfig`` / ``generate.generate_trajectories``: stage 2 of the paper.
- ``minari_io``: dataset layout and writer (documents every stored field).
- ``loader.load_irl_arrays`` / ``loader.read_trajectories``: read back, with checks.

Submodules are imported on use (Minari and matplotlib are slow to import).
"""
