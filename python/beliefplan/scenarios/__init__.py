"""The built-in scenario files (``*.toml``) and the random map generator."""

from ..random_map import random_map, random_map_toml

__all__ = ["random_map", "random_map_toml"]
