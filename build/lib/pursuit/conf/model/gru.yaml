# Recurrent actor (the paper's actor is recurrent): torchrl GRUModule, then an MLP head.
# The critic stays feed-forward. Minibatches are whole rollout chunks (truncated BPTT).
name: gru
gru_hidden: 128
gru_layers: 1
actor_cells: [128]
critic_cells: [128, 128]
activation: tanh
