"""The Python side of the native FMI binaries (fmi2_cs.c, fmi3.c via sbc_native.c).

:func:`fmus.native.compile_binary` embeds this file's text in the binary, which runs
it once per process as the module ``_sbcontrol_native_<FNV-1a of the text>`` (no
import from the FMU or the environment: a binary built from other sources keeps its
own copy).  Standard library only.  The binary calls:

- ``describe2(resources, type_tags)`` / ``describe3(resources, type_tags)``: the
  modelDescription's GUID / instantiation token, variable rows, log categories and
  interface facts; ``type_tags`` are the binary's type codes (the XML element names
  in the order of its ``T_*`` enum: the one table of type codes);
- ``load(resources, module, pattern)``: the slave class of the FMU's slave module,
  imported from ``resources`` -- under a lock, and published in ``sys.modules`` as
  ``import`` does, so a second thread instantiating the same FMU meanwhile waits for
  the module instead of reading a half-executed one;
- ``format_exception(t, v, tb)``: a traceback text for the log;
- ``add_site_dirs(dirs)``: the build's site directories (an interpreter the binary
  started itself).
"""
import os
import re
import sys
import threading
import traceback

_ADDED = []                    # resource folders this module put on sys.path
_LOAD_LOCK = threading.RLock()  # slave module imports (RLock: a slave may instantiate one)
# codes shared with the binaries' enums (sbc_native.h SbcRow): causality, variability,
# initial
CAUSALITY = {'parameter': 0, 'calculatedParameter': 1, 'input': 2, 'output': 3, 'local': 4,
             'independent': 5, 'structuralParameter': 6}
VARIABILITY = {'constant': 0, 'fixed': 1, 'tunable': 2, 'discrete': 3, 'continuous': 4}
INITIAL = {None: 0, 'exact': 1, 'approx': 2, 'calculated': 3}
# an Enumeration variable is read and written as this integer type
ENUMERATION_AS = {2: 'Integer', 3: 'Int64'}


def _type_codes(type_tags, fmi):
    codes = {str(tag): k for k, tag in enumerate(type_tags)}
    codes['Enumeration'] = codes[ENUMERATION_AS[fmi]]
    return codes


def _root(resources):
    import xml.etree.ElementTree as ET
    path = os.path.join(resources, 'sbcontrol_native', 'modelDescription.xml')
    if not os.path.isfile(path):
        path = os.path.join(os.path.dirname(resources), 'modelDescription.xml')
    return path, ET.parse(path).getroot()


def _cats(root):
    return [str(c.get('name')) for c in root.iter('Category')]


def describe2(resources, type_tags):
    """(guid, rows, categories, has CoSimulation); a row is (valueReference, type code,
    causality, variability, initial, 1, name)."""
    types = _type_codes(type_tags, 2)
    path, root = _root(resources)
    rows = []
    for sv in root.iter('ScalarVariable'):
        kind = [types[c.tag] for c in sv if c.tag in types]
        if not kind:
            raise ValueError(f"{path}: variable {sv.get('name')!r} has no type")
        rows.append((int(sv.get('valueReference')), kind[0],
                     CAUSALITY[sv.get('causality', 'local')],
                     VARIABILITY[sv.get('variability', 'continuous')], INITIAL[sv.get('initial')],
                     1, str(sv.get('name'))))
    return (str(root.get('guid') or ''), rows, _cats(root),
            root.find('CoSimulation') is not None)


def describe3(resources, type_tags):
    """(token, rows, categories, has CS, has ME, number of continuous states, number of
    event indicators, CS hasEventMode); rows as describe2's with the element count."""
    types = _type_codes(type_tags, 3)
    path, root = _root(resources)
    mv = root.find('ModelVariables')
    elems = [e for e in (mv if mv is not None else ()) if e.tag in types]
    start = {int(e.get('valueReference')): e.get('start') for e in elems}
    rows = []
    for e in elems:
        size = 1
        for d in e.findall('Dimension'):
            if d.get('start') is not None:
                size *= int(d.get('start'))
            else:
                size *= int(str(start[int(d.get('valueReference'))]).split()[0])
        real = e.tag in ('Float32', 'Float64')
        rows.append((int(e.get('valueReference')), types[e.tag],
                     CAUSALITY[e.get('causality', 'local')],
                     VARIABILITY[e.get('variability', 'continuous' if real else 'discrete')],
                     INITIAL[e.get('initial')], size, str(e.get('name'))))
    size = {r[0]: r[5] for r in rows}
    ms = root.find('ModelStructure')

    def count(tag):
        return 0 if ms is None else sum(size[int(u.get('valueReference'))]
                                        for u in ms.iter(tag))
    cs, me = root.find('CoSimulation'), root.find('ModelExchange')
    event_mode = cs is not None and cs.get('hasEventMode') == 'true'
    return (str(root.get('instantiationToken') or ''), rows, _cats(root), cs is not None,
            me is not None, count('ContinuousStateDerivative'), count('EventIndicator'),
            event_mode)


def load(resources, module, pattern):
    """The class named by ``pattern``'s group 1 in ``resources/<module>.py``, imported
    once per file (another FMU's module of the same name is imported anew)."""
    with _LOAD_LOCK:
        for d in [d for d in _ADDED if not os.path.isdir(d)]:
            _ADDED.remove(d)
            while d in sys.path:
                sys.path.remove(d)
        if resources not in sys.path:
            sys.path.insert(0, resources)
            _ADDED.append(resources)
        path = os.path.join(resources, module + '.py')
        with open(path, encoding='utf-8') as f:
            text = f.read()
        m = re.search(pattern, text, re.M)
        if m is None:
            raise LookupError(f'{path} defines no slave class (pattern {pattern!r})')
        mod = sys.modules.get(module)
        if mod is None or os.path.realpath(getattr(mod, '__file__', None) or '') != \
                os.path.realpath(path):
            import importlib.util
            spec = importlib.util.spec_from_file_location(module, path)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[module] = mod      # as import does (the module may import itself)
            try:
                spec.loader.exec_module(mod)
            except BaseException:
                sys.modules.pop(module, None)
                raise
        return getattr(mod, m.group(1))


def format_exception(t, v, tb):
    return ''.join(traceback.format_exception(t, v, tb))


def add_site_dirs(dirs):
    import site
    for d in dirs.split(os.pathsep):
        if d and os.path.isdir(d) and d not in sys.path:
            site.addsitedir(d)
