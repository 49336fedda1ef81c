"""Build script: the wheel carries the ``artisynth-server`` binary.

The project's metadata is in ``pyproject.toml``; this file only adds the server binary, built by
setuptools-rust (a ``RustBin``: ``cargo build --release --locked --bin artisynth-server`` of
``../server``), which pip installs into the environment's scripts directory (``bin/``) next to
the ``artisynth-rl`` command, where :func:`artisynth_rl.find_server_binary` finds it. The wheel
is ``py3-none-<platform>``: the binary does not depend on the Python version.

- ``pip wheel ./client-py`` (or ``pip install ./client-py``) builds the server with cargo, into the
  repository's ``target/``.
- ``ARTISYNTH_SERVER_PREBUILT=/path/to/artisynth-server pip wheel ./client-py`` packages that
  binary instead of running cargo (CI, which has built it already).
- Editable installs (``pip install -e client-py``) do not build it: in a checkout,
  ``launch_server()`` uses ``$ARTISYNTH_SERVER_BIN`` or ``target/release/artisynth-server``.

The build needs the checkout around ``client-py`` (``../server``, ``../sim``, the workspace's
``Cargo.toml`` and ``Cargo.lock``): build the wheel in place, as pip does, not from an sdist.
"""

from __future__ import annotations

import os
from pathlib import Path

from setuptools import setup
from setuptools.command.bdist_wheel import bdist_wheel
from setuptools_rust import RustBin, Strip
from setuptools_rust import build_rust as _build_rust

#: Environment variable: a server binary to package instead of building one.
PREBUILT_ENV = "ARTISYNTH_SERVER_PREBUILT"
HERE = Path(__file__).resolve().parent


class build_rust(_build_rust):
    """setuptools-rust's ``build_rust``, skipped for editable installs, or copying a prebuilt binary."""

    def run(self) -> None:
        build_ext = self.get_finalized_command("build_ext")
        if getattr(build_ext, "editable_mode", False) or self.inplace:
            print("artisynth-rl: editable install, the server binary is not built (see setup.py)")
            return
        prebuilt = os.environ.get(PREBUILT_ENV)
        if not prebuilt:
            super().run()
            return
        path = Path(prebuilt).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"${PREBUILT_ENV} names {path}, which is not a file")
        print(f"artisynth-rl: packaging the prebuilt server {path} (${PREBUILT_ENV})")
        for ext in self.extensions:
            self.install_extension(ext, [(ext.name, str(path))], None)  # type: ignore[list-item]


class bdist_wheel_any_python(bdist_wheel):
    """Tag the wheel ``py3-none-<platform>``: it holds a native program, but no extension module."""

    def get_tag(self) -> tuple[str, str, str]:
        _, _, plat = super().get_tag()
        return "py3", "none", plat


setup(
    rust_extensions=[
        RustBin(
            "artisynth-server",
            path=str(HERE.parent / "server" / "Cargo.toml"),
            args=["--bin", "artisynth-server"],
            cargo_manifest_args=["--locked"],
            strip=Strip.Debug,
        )
    ],
    cmdclass={"build_rust": build_rust, "bdist_wheel": bdist_wheel_any_python},
)
