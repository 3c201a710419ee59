"""Figures and reports (thin, impure shells over the numerical core).

:mod:`bayes_gpdm.report.palette` holds every colour the figures use (CAM16-UCS, CVD-checked). Its
names are re-exported here lazily (PEP 562), so importing another report module does not pay for
importing colour-science (several seconds).
"""

_PALETTE_NAMES = (
    "DEFAULT_RAMP_HUE",
    "MIN_DELTA_E",
    "MODELS",
    "VISIONS",
    "PaletteDesign",
    "cvd_report",
    "design_state_palette",
    "foot_colours",
    "model_colours",
    "neutral_colour",
    "quantile_band_colours",
    "ramp_colormap",
    "sequential_ramp",
    "state_colours",
    "state_palette",
)

__all__ = list(_PALETTE_NAMES)


def __getattr__(name):
    if name in _PALETTE_NAMES:
        from . import palette

        return getattr(palette, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_PALETTE_NAMES))
