"""Environments for stt-rl: turtlebot, cartpole and spacecraft, as analytic JAX and as MJX."""
