"""Python modules generated from text: the rope model of each parameter set
(:mod:`~sbcontrol_core.hyperbolic.ropes`) and the parabolic controller's Taylor recurrence
written out per tape (:mod:`~sbcontrol_core.parabolic.taylor_code`).

Such a module is written once to a cache folder under the hash of its text, so that numba's
disk cache (keyed by the file's content) serves the next process, and it is executed from the
text itself: a file in that folder that holds other text (tampered, truncated, written by
another version) is rewritten, and never executed.  The cache root is also where the
kernels are cached (:func:`cache_dir`).
"""
from __future__ import annotations

import hashlib
import os
import sys

__all__ = ["cache_dir", "load_generated"]


def cache_dir():
    """Cache directory of kernels and generated modules: ``$SBCONTROL_CACHE`` or
    ``~/.cache/sbcontrol``.

    Returns
    -------
    str
        Not created here.
    """
    return os.environ.get("SBCONTROL_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                              "sbcontrol")


def load_generated(src, prefix, kind):
    """The module of the text ``src``, named ``<prefix><hash of src>``.

    Parameters
    ----------
    src : str
        Python source.
    prefix : str
        Module name prefix (``"sbcontrol_rope_"``).
    kind : str
        Sub-folder of :func:`cache_dir` for the file; when it cannot be written, a private
        temporary folder removed when the process exits.

    Returns
    -------
    module
        Imported once per process (``sys.modules``); its functions' source file is the
        cached file, which holds ``src``.

    Examples
    --------
    >>> mod = load_generated("ANSWER = 42\\n", "sbcontrol_doc_", "doctest")
    >>> mod.ANSWER, mod.__name__.startswith("sbcontrol_doc_")
    (42, True)
    """
    name = prefix + hashlib.sha256(src.encode()).hexdigest()[:16]
    if name in sys.modules:
        return sys.modules[name]
    path = None
    for folder in (os.path.join(cache_dir(), kind), None):
        if folder is None:                   # the cache is not writable: a private folder
            import atexit
            import shutil
            import tempfile
            folder = tempfile.mkdtemp(prefix=prefix)
            atexit.register(shutil.rmtree, folder, True)
        path = os.path.join(folder, name + ".py")
        try:
            with open(path) as fh:
                if fh.read() == src:
                    break
        except (OSError, UnicodeDecodeError):
            pass
        try:                                 # written whole or not at all
            os.makedirs(folder, exist_ok=True)
            tmp = f"{path}.{os.getpid()}.tmp"
            with open(tmp, "w") as fh:
                fh.write(src)
            os.replace(tmp, path)
            break
        except OSError:
            continue
    import types
    mod = types.ModuleType(name)
    mod.__file__ = path
    sys.modules[name] = mod
    try:                                     # the text itself, whatever the file holds now
        exec(compile(src, path, "exec"), mod.__dict__)
    except BaseException:
        del sys.modules[name]
        raise
    return mod
