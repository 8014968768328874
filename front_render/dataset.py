"""`front_render.dataset`, the name the README gives it: the module is front_render.consume.dataset."""

from .consume.dataset import *  # noqa: F403
