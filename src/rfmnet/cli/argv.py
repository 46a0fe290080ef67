"""The command line before Hydra reads it: an override Hydra's grammar cannot read (a path with
a space that the shell split into two words, a value with non-ASCII characters) gets our
message with the quoting that works, instead of Hydra's lexer error."""

from __future__ import annotations


def check_override_syntax(argv: list[str], script: str) -> None:
    """Raise :class:`~rfmnet.errors.ConfigError` for the first override of ``argv`` (the
    arguments after the script) that Hydra's override grammar cannot parse, saying how to
    quote it; flags (``-m``, ``--cfg``...) and what follows them are left to Hydra."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    from rfmnet.errors import ConfigError

    parser = OverridesParser.create()
    previous, after_flag = None, False
    for arg in argv:
        if arg.startswith("-"):
            previous, after_flag = None, True
            continue
        if after_flag and "=" not in arg:  # a flag's value: --cfg job, --config-name NAME
            after_flag = False
            continue
        after_flag = False
        try:
            parser.parse_override(arg)
        except HydraException as exc:
            raise ConfigError(_advice(arg, previous, script, exc)) from None
        previous = arg


def _advice(arg: str, previous: str | None, script: str, exc: Exception) -> str:
    if "=" not in arg and previous is not None and "=" in previous:
        key, value = previous.split("=", 1)
        return (
            f"{script}: '{arg}' is not an override: the shell split '{previous} {arg}' at the "
            f"space. A value with spaces needs two quotes, the shell's and Hydra's: "
            f"'{key}=\"{value} {arg}\"'"
        )
    if "=" in arg:
        key, value = arg.split("=", 1)
        if not value.isascii() or " " in value:
            return (
                f"{script}: Hydra cannot read the value of {key} unquoted ({value!r} has spaces or "
                f"characters outside ASCII): quote the value for Hydra, inside the shell's quotes: "
                f"'{key}=\"{value}\"'"
            )
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return f"{script}: cannot read the override '{arg}' ({first}); see python {script} --help"
