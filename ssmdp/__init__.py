"""ssmdp: strategically-timed state-observation attacks on deep RL agents."""

__version__ = "0.1.0"
