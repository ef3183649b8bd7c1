"""Packaging beyond pyproject.toml: the wheel carries the top-level ``targets/`` and ``models/``.

They stay where the layout puts them (the repository's top level); in the wheel they are
installed as ``snncompiler/_shipped/targets`` and ``snncompiler/_shipped/models`` (with the
baselines of ``snnc experiment`` in ``models/baselines/``), where
:func:`snncompiler.shipped.shipped_dir` finds them when the package is not a checkout.
"""

from setuptools import find_packages, setup

SHIPPED = {"snncompiler._shipped.targets": "targets", "snncompiler._shipped.models": "models"}

setup(
    packages=find_packages(include=["snncompiler", "snncompiler.*"]) + list(SHIPPED),
    package_dir=SHIPPED,
    package_data={"snncompiler._shipped.targets": ["*.yaml"],
                  "snncompiler._shipped.models": ["*.py", "*.pt", "*.yaml", "*.md", "baselines/*.pt"]},
    exclude_package_data={"snncompiler._shipped.models": ["*.png"]},
)
