"""`front_render.integrations`, the name the README gives it: the module is front_render.train.integrations."""

from .train.integrations import *  # noqa: F403
