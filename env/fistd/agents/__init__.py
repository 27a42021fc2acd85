"""What agents import: the SB3 vectorised env adapter (``fistd.agents.sb3``), the policy network
for tactile clouds (``fistd.agents.extractor``, needs torch) and trained checkpoints
(``fistd.agents.checkpoints``). Nothing here imports torch until it is used."""
