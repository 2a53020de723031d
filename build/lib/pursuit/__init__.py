"""pursuit: multi-agent reinforcement learning on 3D pursuit-evasion in voxel cities, on TorchRL."""

__version__ = "0.1.0"
