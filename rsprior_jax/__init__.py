"""rsprior_jax: state representation learning with reward-shaped priors + Double DQN, in JAX/MJX."""

__version__ = "0.1.0"
