"""What agents import: the SB3 vectorised env adapter (``fistd.agents.sb3``), the policy network
for tactile clouds (``fistd.agents.extractor``, needs torch), the env registered for Ray RLlib and
RLlib checkpoints as policies (``fistd.agents.rllib``, needs the ``[ray]`` extra) and trained
checkpoints (``fistd.agents.checkpoints``). Nothing here imports torch or ray until it is used."""
