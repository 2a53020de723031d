# Independent PPO: every agent's value conditions on its own observation; one shared critic network.
name: ippo
critic: decentralised
