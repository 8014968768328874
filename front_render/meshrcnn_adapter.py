"""`front_render.meshrcnn_adapter`, the name the README gives it: the module is front_render.train.meshrcnn_adapter."""

from .train.meshrcnn_adapter import *  # noqa: F403
