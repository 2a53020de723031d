# Feed-forward actor and critic (torchrl MultiAgentMLP, parameters shared by all agents).
name: mlp
actor_cells: [128, 128]
critic_cells: [128, 128]
activation: tanh
