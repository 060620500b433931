"""One registry shape for every kind of plugin that is chosen by name (reasoners, segmenters, ...)."""

from __future__ import annotations


class Registry(dict):
    """Plugin classes by name; ``register`` is the class decorator, ``make`` builds one from its config."""

    def __init__(self, kind: str):
        super().__init__()
        self.kind = kind

    def register(self, name: str):
        def add(cls):
            cls.name = name
            self[name] = cls
            return cls
        return add

    def make(self, name: str, **config):
        if name not in self:
            raise ValueError(f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self))}")
        return self[name](**config)
