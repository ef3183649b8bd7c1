"""snncompiler: spiking networks from PyTorch onto Intel Loihi 1, proven bit-exact.

The Python API (:mod:`snncompiler.api`) is reached from here, loaded on first use (PEP 562),
so ``import snncompiler`` (and the ``snnc`` command line) stays light::

    build = snncompiler.compile(model, input_shape=(2, 128, 128), target="kapoho-bay")
    build = snncompiler.load("build/dodgenet-kapoho-bay")
"""

__version__ = "0.1.0"

#: Names this package hands out from :mod:`snncompiler.api`.
_API = ("compile", "load", "Compiled")


def __getattr__(name: str):
    if name in _API:
        from snncompiler import api
        return getattr(api, name)
    raise AttributeError(f"module 'snncompiler' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
