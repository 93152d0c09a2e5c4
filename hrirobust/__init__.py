"""hrirobust: a command-line toolkit for safe, robust human-AI systems.

`import hrirobust.envs` registers the gymnasium envs, as gymnasium plugin packages do:
`import hrirobust.envs; gymnasium.make("hrirobust/ItchScratching-v0")`. The top-level package
stays free of imports, so every layer (core first) imports only what it uses.
"""

__version__ = "0.1.0"
