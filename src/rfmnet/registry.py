"""Name -> class registries of the config choices (``backbone=``, ``fmap=``, ``loss=``, ``optim``).

One mechanism for every choice: a class registers under the name its config file gives in
``name:``, and :meth:`Registry.build` checks the config's arguments against the class's
constructor before building it, so a typo fails with one :class:`~rfmnet.errors.ConfigError`
naming the valid choices or arguments, before any heavy work starts::

    BACKBONES = Registry("backbone", package="rfmnet.backbones", ignore_case=True)

    @BACKBONES.register("mynet")
    class MyNet(nn.Module): ...

    net = BACKBONES.build("mynet", in_channels=16)

A registry with a ``package`` imports every module of that package on first use, so a class in a
new file of the package is found without importing the file anywhere. A registry is a mapping
(``name in reg``, ``reg[name]``, ``list(reg)``), which tests may patch (``monkeypatch.setitem``).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from collections.abc import Callable, Iterator, MutableMapping
from typing import Any, TypeVar

from rfmnet.errors import ConfigError

__all__ = ["Registry"]

T = TypeVar("T", bound=Callable[..., Any])


class Registry(MutableMapping[str, Callable[..., Any]]):
    """Classes (or factories) by name, in registration order.

    Args:
        kind: what is registered, for the messages (``"backbone"``: "unknown backbone ...").
        package: a package whose modules are all imported on first use (their decorators then
            register their classes); ``None``: only what was registered explicitly.
        ignore_case: names are case-insensitive (stored lower case).
    """

    def __init__(self, kind: str, package: str | None = None, ignore_case: bool = False) -> None:
        self.kind = kind
        self.package = package
        self.ignore_case = ignore_case
        self._entries: dict[str, Callable[..., Any]] = {}
        self._discovered = package is None

    # ------------------------------------------------------------------ registering
    def register(self, name: str) -> Callable[[T], T]:
        """Class decorator: ``@REG.register("name")`` adds the class under ``name``."""

        def decorator(cls: T) -> T:
            self.add(name, cls)
            return cls

        return decorator

    def add(self, name: str, cls: Callable[..., Any]) -> None:
        """Add ``cls`` under ``name``.

        Raises:
            ConfigError: ``name`` is taken by another class (two files claim one name).
        """
        key = self._key(name)
        old = self._entries.get(key)
        if old is not None and old is not cls:
            raise ConfigError(
                f"{self.kind} {key!r} is registered twice: {_qualname(old)} and {_qualname(cls)}; "
                "rename one of them"
            )
        self._entries[key] = cls

    # ------------------------------------------------------------------ looking up
    def names(self) -> list[str]:
        """The registered names, in registration order."""
        return list(self._all())

    def lookup(self, name: str) -> Callable[..., Any]:
        """The class registered under ``name``.

        Raises:
            ConfigError: unknown name (the message lists the valid ones).
        """
        entries = self._all()
        key = self._key(name)
        if key not in entries:
            raise ConfigError(f"unknown {self.kind} {name!r}; valid choices: {', '.join(entries)}")
        return entries[key]

    def build(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Instantiate the class registered under ``name`` with ``cls(*args, **kwargs)``.

        ``args`` are the caller's positional arguments (an optimizer's parameters), not config
        options: the messages leave them out.

        Raises:
            ConfigError: unknown name, arguments the class does not take, or required arguments
                missing (the messages list the arguments it takes).
        """
        cls = self.lookup(name)
        accepted, required, open_ended = _parameters(cls)
        accepted, required = accepted[len(args) :], required - set(accepted[: len(args)])
        key = self._key(name)
        unknown = sorted(set(kwargs) - set(accepted))
        if unknown and not open_ended:
            raise ConfigError(
                f"{self.kind} {key!r} does not take {', '.join(unknown)}; "
                f"it accepts {', '.join(accepted)}"
            )
        missing = [p for p in accepted if p in required and p not in kwargs]
        if missing:
            raise ConfigError(
                f"{self.kind} {key!r} needs {', '.join(missing)}; it accepts {', '.join(accepted)}"
            )
        return cls(*args, **kwargs)

    # ------------------------------------------------------------------ the mapping
    def __getitem__(self, name: str) -> Callable[..., Any]:
        return self._all()[self._key(name)]

    def __setitem__(self, name: str, cls: Callable[..., Any]) -> None:
        self._entries[self._key(name)] = cls  # replaces silently, unlike add

    def __delitem__(self, name: str) -> None:
        del self._entries[self._key(name)]

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._all()))

    def __len__(self) -> int:
        return len(self._all())

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._key(name) in self._all()

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {self.names()})"

    # ------------------------------------------------------------------ helpers
    def _key(self, name: str) -> str:
        return str(name).lower() if self.ignore_case else str(name)

    def _all(self) -> dict[str, Callable[..., Any]]:
        """The entries, after importing the package's modules once (see ``package``)."""
        if not self._discovered:
            self._discovered = True  # first: a module that reads the registry must not recurse
            package = importlib.import_module(self.package)
            for info in pkgutil.iter_modules(package.__path__):
                importlib.import_module(f"{self.package}.{info.name}")
        return self._entries


def _parameters(cls: Callable[..., Any]) -> tuple[list[str], set[str], bool]:
    """The constructor arguments of ``cls``: ``(accepted, required, open_ended)``.

    A constructor that passes ``**kwargs`` on to its base class accepts the base's arguments too
    (the classes of the MRO are read until one takes no ``**kwargs``); ``open_ended``: the chain
    never ends (``**kwargs`` all the way), so any keyword may be valid.
    """
    accepted: list[str] = []
    required: set[str] = set()
    init_owners = (
        [k for k in cls.__mro__ if "__init__" in vars(k)] if inspect.isclass(cls) else [cls]
    )
    for owner in init_owners:
        init = vars(owner)["__init__"] if inspect.isclass(owner) else owner
        params = list(inspect.signature(init).parameters.values())
        if inspect.isclass(owner):
            params = params[1:]  # self
        for p in params:  # the first class to declare an argument decides its default
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in accepted:
                accepted.append(p.name)
                if p.default is inspect.Parameter.empty:
                    required.add(p.name)
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            return accepted, required, False
    return accepted, required, True


def _qualname(cls: Callable[..., Any]) -> str:
    return f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', repr(cls))}"
