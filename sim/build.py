"""The one check of whether the generator builds a configuration.

The model runs every valid :class:`~orbacc.model.OrbConfig`; the hardware generator builds a
subset of them. :func:`check_buildable` is the single place that says which, for every caller
that builds or simulates the core (``orbacc generate``, ``orbacc regress``, the simulator
backends, synthesis), so that all of them refuse a configuration with the same one line. It
imports nothing but the model (no Amaranth), so a command refuses before any generation starts.

:data:`NOT_BUILT` lists the fields whose other values are not built yet; widening what the
hardware builds is an edit of that table.
"""

from orbacc.model import ConfigError, OrbConfig

__all__ = ["NOT_BUILT", "check_buildable"]

#: Per field: the values the generator builds, and what the other values still lack.
NOT_BUILT = {
    "pixels_per_clock": ((1,), "2, 4 and 8 pixels per clock are in the model only"),
    "levels": ((1,), "the pyramid is in the model only"),
}


def check_buildable(config, what="the generated core"):
    """Raise unless the hardware generator builds ``config``.

    Parameters
    ----------
    config : OrbConfig
    what : str
        What needs the configuration, for the message of a configuration that is not
        bit-exact (``"the generator"``, ``"the generated core"``).

    Returns
    -------
    OrbConfig
        ``config``.

    Raises
    ------
    TypeError
        If ``config`` is not an OrbConfig.
    orbacc.model.ConfigError
        If it is not bit-exact, or has a value of :data:`NOT_BUILT` that is not built yet; the
        message is one line, ``"<field> must be <values>, not <value> (...)"``.
    """
    if not isinstance(config, OrbConfig):
        raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
    config.require_exact(what)
    for field, (built, why) in NOT_BUILT.items():
        value = getattr(config, field)
        if value not in built:
            values = " or ".join(str(v) for v in built)
            raise ConfigError(f"{field} must be {values}, not {value} ({field}={value} is not "
                              f"built yet: {why})")
    return config

