"""Describe this CPython for an FMU that embeds it: one ``key=value`` per line.

Run as ``python3.X -I -S python_probe.py``.  The FMI shim's Python start-up
(``fmukit_python.c``) runs it on every candidate interpreter of a machine
when the recorded one is missing, and the FMU build
(:func:`fmu_build.shim.python_runtime_text`) runs it to write
``resources/python_runtime.txt``: one description, one implementation.

- ``executable``: the interpreter, symbolic links resolved (not a virtual
  environment's link to it);
- ``version``: ``3.X``; ``abiflags``: ``sys.abiflags`` (``d`` debug and
  ``t`` free-threaded builds cannot run the FMU's binaries);
- ``libpython``: the shared libpython to load, or nothing if this build has
  none (a static build cannot be embedded by a C host);
- ``home``: ``sys.base_prefix``, the interpreter's installation.

The script uses the standard library only and writes nothing.
"""

import os
import sys
import sysconfig


def shared_libpython() -> str:
    """The interpreter's shared libpython: LIBDIR, or ``<base_prefix>/lib`` (relocated builds)."""
    names = [sysconfig.get_config_var(key) for key in ("INSTSONAME", "LDLIBRARY")]
    folders = [sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")]
    for folder in filter(None, folders):
        for name in names:
            # LDLIBRARY is libpython3.X.a for a static build: only shared objects count.
            if name and ".so" in name and os.path.isfile(os.path.join(folder, name)):
                return os.path.realpath(os.path.join(folder, name))
    return ""


def description() -> str:
    fields = {
        "executable": os.path.realpath(sys.executable),
        "version": f"{sys.version_info[0]}.{sys.version_info[1]}",
        "abiflags": getattr(sys, "abiflags", ""),
        "libpython": shared_libpython(),
        "home": sys.base_prefix,
    }
    return "".join(f"{key}={value}\n" for key, value in fields.items())


if __name__ == "__main__":
    sys.stdout.write(description())
