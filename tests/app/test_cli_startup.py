"""The command line loads a command's module only when that command runs."""

from __future__ import annotations

import importlib
import subprocess
import sys

import click

from wildbench.app.cli import COMMANDS


def test_every_command_is_mapped_to_the_module_that_registers_it():
    for module in set(COMMANDS.values()):
        group = click.Group()
        importlib.import_module(module).register(group)
        assert sorted(group.commands) == sorted(k for k, v in COMMANDS.items() if v == module), module


def test_ate_does_not_import_the_reconstructors_or_scipy(tmp_path):
    ref = tmp_path / "ref.txt"
    ref.write_text("".join(f"{i * 0.1:.1f} {i:.1f} 0 0 0 0 0 1\n" for i in range(10)))
    code = ("import sys; from wildbench.app.cli import main\n"
            f"try: main(['ate', {str(ref)!r}, {str(ref)!r}])\n"
            "except SystemExit: pass\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('reconstructors', 'scipy', 'pycolmap', 'torch'))\n"
            "print('LOADED', bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "rmse" in out
    assert out.strip().endswith("LOADED []"), out
