# MAPPO: a centralised critic on the 338-D global state (plus the agent's index), decentralised actor.
name: mappo
critic: centralised
