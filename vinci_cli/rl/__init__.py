"""The reinforcement-learning wing: the Gymnasium environment and its encoders, DDPG, the
run configuration and the training run. It imports ``rewards/``, ``model/``, ``sketch/``."""
