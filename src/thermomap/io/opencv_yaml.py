"""OpenCV FileStorage YAML: read what OpenCV 4, OpenCV 5 and the seed wrote; write the seed's layout.

The reader is PyYAML with a small :class:`yaml.SafeLoader` subclass: it accepts OpenCV 4's
non-standard ``%YAML:1.0`` header (and OpenCV 5's ``%YAML 1.2``), turns ``!!opencv-matrix``
and ``!!opencv-nd-matrix`` nodes into numpy arrays, and resolves plain scalars the way
OpenCV does: decimal integers become ``int``, reals (``1.5e-05``, ``1e+20``, ``0.``, ``.Nan``,
``-.Inf``) become ``float``, everything else stays a string (``yes`` is not a boolean).

The writer produces exactly the layout of the seed's Appendix A::

    %YAML:1.0
    calibrationDate: "Mon Jun 13 17:40:09 2016\\n"
    cameraMatrix: !!opencv-matrix
       rows: 3
       cols: 3
       dt: d
       data: [ 7.9779318641666737e+02, 0., 3.9059562691094516e+02,
               0., 7.9779318641666737e+02, 2.8346012164769610e+02,
               0., 0., 1. ]

Numbers are formatted as OpenCV 4 does (``%.16e`` for ``d``, ``%.8e`` for ``f``, ``N.`` for
integral values, ``.Nan``/``.Inf``); the ``data`` list wraps before a line would pass
64 characters, continuation lines start under the first element, and when a matrix holds
negative numbers a non-negative element opening a line gets one more space so the digits
line up (as in the seed). Both ``cv2.FileStorage`` and :func:`read_opencv_yaml` read it back.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.errors import InputError
from thermomap.io.atomic import atomic_path
from thermomap.limits import check_yaml_depth

__all__ = ["read_opencv_yaml", "write_opencv_yaml"]

# OpenCV's type letters; u..d are OpenCV 4's, h/b/n/U were added by OpenCV 5.
_DT_TO_DTYPE: dict[str, np.dtype[Any]] = {
    "u": np.dtype(np.uint8),
    "c": np.dtype(np.int8),
    "w": np.dtype(np.uint16),
    "s": np.dtype(np.int16),
    "i": np.dtype(np.int32),
    "f": np.dtype(np.float32),
    "d": np.dtype(np.float64),
    "h": np.dtype(np.float16),
    "b": np.dtype(np.bool_),
    "n": np.dtype(np.uint32),
    "U": np.dtype(np.uint64),
}
# What the writer emits: OpenCV 4 can read these.
_WRITABLE_DT = {np.dtype(v): k for k, v in _DT_TO_DTYPE.items() if k in "ucwsifd"}
_DT_RE = re.compile(r"^([1-9][0-9]*)?([a-zA-Z])$")
_HEADER_RE = re.compile(r"^%YAML[: ]\s*1\.[0-9]+[ \t]*(?=\r?\n|$)")
_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_INT_RE = re.compile(r"^[-+]?[0-9]+$")
_FLOAT_RE = re.compile(
    r"^[-+]?(?:(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|[0-9]+[eE][-+]?[0-9]+"
    r"|\.(?:inf|Inf|INF)|\.(?:nan|NaN|Nan|NAN))$"
)
_LINE_WIDTH = 64
_DATA_PREFIX = "   data: [ "
_INDENT = "   "


class _OpenCVLoader(yaml.SafeLoader):
    """SafeLoader that reads OpenCV FileStorage YAML (see the module docstring)."""

    def __init__(self, stream: str) -> None:
        # PyYAML rejects "%YAML:1.0" (and a directive needs "---", which the seed omits):
        # turn the header into a comment, which keeps every line number.
        super().__init__(_HEADER_RE.sub(lambda m: "#" + m.group(0), stream, count=1))


def _construct_int(loader: _OpenCVLoader, node: yaml.ScalarNode) -> int:
    return int(loader.construct_scalar(node), 10)


def _construct_float(loader: _OpenCVLoader, node: yaml.ScalarNode) -> float:
    text = str(loader.construct_scalar(node)).lower()
    if text.endswith(".nan"):
        return math.nan
    if text.endswith(".inf"):
        return -math.inf if text.startswith("-") else math.inf
    return float(text)


def _matrix_error(node: yaml.Node, problem: str) -> yaml.constructor.ConstructorError:
    return yaml.constructor.ConstructorError(None, None, problem, node.start_mark)


def _matrix_data(loader: _OpenCVLoader, node: yaml.Node) -> tuple[dict[Any, Any], np.dtype[Any], int]:
    """Common part of both matrix tags: the mapping, the element dtype and the channel count."""
    if not isinstance(node, yaml.MappingNode):
        raise _matrix_error(node, f"{node.tag.rsplit(':', 1)[-1]} must be a mapping")
    fields = loader.construct_mapping(node, deep=True)
    dt = fields.get("dt")
    match = _DT_RE.match(dt) if isinstance(dt, str) else None
    if match is None or match.group(2) not in _DT_TO_DTYPE:
        raise _matrix_error(node, f"unknown matrix dt {dt!r} (expected one of {''.join(_DT_TO_DTYPE)})")
    channels = int(match.group(1) or 1)
    return fields, _DT_TO_DTYPE[match.group(2)], channels


def _to_array(
    node: yaml.Node, data: object, dtype: np.dtype[Any], shape: tuple[int, ...]
) -> npt.NDArray[Any]:
    if data is None and math.prod(shape) == 0:
        data = []
    raw = np.asarray(data) if isinstance(data, list) else np.asarray(None)
    if raw.ndim != 1 or raw.dtype.kind not in "iuf":
        raise _matrix_error(node, "matrix data must be a flat list of numbers")
    expected = math.prod(shape)
    if raw.size != expected:
        raise _matrix_error(node, f"matrix data has {raw.size} values, expected {expected} for shape {shape}")
    if dtype.kind in "iub":
        if raw.dtype.kind == "f" and not (np.isfinite(raw).all() and (raw == np.round(raw)).all()):
            raise _matrix_error(node, f"matrix of dtype {dtype.name} holds non-integer values")
        low, high = (0, 1) if dtype.kind == "b" else (np.iinfo(dtype).min, np.iinfo(dtype).max)
        if raw.size and (raw.min() < low or raw.max() > high):
            raise _matrix_error(node, f"matrix values out of range for dtype {dtype.name}")
    return raw.astype(dtype).reshape(shape)


def _is_size(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _construct_matrix(loader: _OpenCVLoader, node: yaml.Node) -> npt.NDArray[Any]:
    fields, dtype, channels = _matrix_data(loader, node)
    rows, cols = fields.get("rows"), fields.get("cols")
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (rows, cols)):
        raise _matrix_error(
            node, f"matrix rows and cols must be non-negative integers, got {rows!r}, {cols!r}"
        )
    assert isinstance(rows, int) and isinstance(cols, int)
    shape = (rows, cols) if channels == 1 else (rows, cols, channels)
    return _to_array(node, fields.get("data"), dtype, shape)


def _construct_nd_matrix(loader: _OpenCVLoader, node: yaml.Node) -> npt.NDArray[Any]:
    fields, dtype, channels = _matrix_data(loader, node)
    sizes = fields.get("sizes")
    if not (isinstance(sizes, list) and sizes and all(_is_size(v) for v in sizes)):
        raise _matrix_error(node, f"nd-matrix sizes must be a list of non-negative integers, got {sizes!r}")
    shape = (*sizes, channels) if channels > 1 else tuple(sizes)
    return _to_array(node, fields.get("data"), dtype, shape)


# Only OpenCV's scalar types: start from no implicit resolvers at all (no bool, timestamp, ...).
_OpenCVLoader.yaml_implicit_resolvers = {}
_OpenCVLoader.add_implicit_resolver("tag:yaml.org,2002:int", _INT_RE, list("-+0123456789"))
_OpenCVLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_RE, list("-+0123456789."))
_OpenCVLoader.add_implicit_resolver(
    "tag:yaml.org,2002:null", re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""]
)
_OpenCVLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_OpenCVLoader.add_constructor("tag:yaml.org,2002:float", _construct_float)
_OpenCVLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _construct_matrix)
_OpenCVLoader.add_constructor("tag:yaml.org,2002:opencv-nd-matrix", _construct_nd_matrix)


def _yaml_error_message(err: yaml.YAMLError) -> str:
    if isinstance(err, yaml.MarkedYAMLError):
        mark = err.problem_mark or err.context_mark
        problem = err.problem or err.context or "invalid YAML"
        where = f"line {mark.line + 1}: " if mark is not None else ""
        return " ".join(f"{where}{problem}".split())
    return " ".join(str(err).split())


def read_opencv_yaml(path: str | os.PathLike[str]) -> dict[str, object]:
    """Read an OpenCV FileStorage YAML file.

    Parameters
    ----------
    path
        File written by OpenCV 4 (``%YAML:1.0``), OpenCV 5 (``%YAML 1.2``), the seed, or
        :func:`write_opencv_yaml`.

    Returns
    -------
    dict
        Top-level entries in file order. ``!!opencv-matrix`` entries are numpy arrays of
        shape ``(rows, cols)`` (``(rows, cols, cn)`` for a multi-channel ``dt`` such as
        ``3f``) with the dtype named by ``dt``; ``!!opencv-nd-matrix`` entries have shape
        ``sizes``. Integers, reals and strings are Python values; nested maps and
        sequences are dicts and lists.

    Raises
    ------
    InputError
        The file cannot be read, is empty, is not valid YAML (the message gives the line),
        is not a mapping, or holds a malformed matrix (unknown ``dt``, data length not
        ``rows * cols``, non-numeric data).
    """
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read: {err}", path) from err
    check_yaml_depth(text, path)
    try:
        loader = _OpenCVLoader(text)
        try:
            content = loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as err:
        raise InputError(f"not valid OpenCV YAML: {_yaml_error_message(err)}", path) from err
    except (ValueError, OverflowError) as err:  # e.g. an int too large for the dtype conversions
        raise InputError(f"not valid OpenCV YAML: {err}", path) from err
    except RecursionError as err:  # [[[[...]]]]: the loader nests one Python frame a level
        raise InputError("not valid OpenCV YAML: nested too deeply", path) from err
    if content is None:
        raise InputError("empty file, expected an OpenCV FileStorage mapping", path)
    if not isinstance(content, dict):
        raise InputError(f"expected a mapping at the top level, got {type(content).__name__}", path)
    return {str(k): v for k, v in content.items()}


def _format_double(value: float) -> str:
    """A float64 as OpenCV 4 prints it (``doubleToString``)."""
    if math.isnan(value):
        return ".Nan"
    if math.isinf(value):
        return "-.Inf" if value < 0 else ".Inf"
    if value.is_integer() and abs(value) < 2**31:
        return f"{int(value)}."
    return f"{value:.16e}"


def _format_float32(value: float) -> str:
    """A float32 as OpenCV 4 prints it (``floatToString``)."""
    if math.isnan(value) or math.isinf(value) or (value.is_integer() and abs(value) < 2**31):
        return _format_double(value)
    return f"{value:.8e}"


def _format_string(value: str) -> str:
    bad = [c for c in value if ord(c) < 32 and c not in "\n\t\r"]
    if bad:
        raise ValueError(f"string {value!r} holds control characters OpenCV cannot store")
    escaped = value.replace("\\", "\\\\").replace('"', '\\"')
    escaped = escaped.replace("\n", "\\n").replace("\t", "\\t").replace("\r", "\\r")
    return f'"{escaped}"'


def _format_scalar(value: object) -> str:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError("booleans have no OpenCV FileStorage type; store 0/1 or a string")
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return _format_double(float(value))
    if isinstance(value, str):
        return _format_string(value)
    raise TypeError(f"cannot write a {type(value).__name__} to OpenCV YAML")


def _wrap_items(items: Sequence[str], first_prefix: str, indent: str, closing: str) -> list[str]:
    """Flow-sequence lines: items separated by ``, ``, wrapped before ``_LINE_WIDTH``."""
    if not items:
        return [first_prefix.rstrip() + closing.strip()]
    signed = any(s.startswith("-") for s in items)
    lines: list[str] = []
    line = first_prefix + items[0]
    for item in items[1:]:
        if len(line) + 1 + len(item) + 1 > _LINE_WIDTH:
            lines.append(line + ",")
            line = indent + (" " if signed and not item.startswith("-") else "") + item
        else:
            line += ", " + item
    lines.append(line + closing)
    return lines


def _matrix_lines(name: str, array: npt.NDArray[Any]) -> list[str]:
    if array.ndim == 1:
        array = array.reshape(-1, 1)
    if array.ndim != 2:
        raise ValueError(f"{name}: matrices must have shape (rows, cols) or (n,), got {array.shape}")
    dt = _WRITABLE_DT.get(array.dtype)
    if dt is None:
        raise ValueError(
            f"{name}: dtype {array.dtype} has no OpenCV 4 type; use one of "
            f"{', '.join(sorted(str(d) for d in _WRITABLE_DT))}"
        )
    flat = array.reshape(-1).tolist()
    if dt == "d":
        items = [_format_double(v) for v in flat]
    elif dt == "f":
        items = [_format_float32(v) for v in flat]
    else:
        items = [str(v) for v in flat]
    return [
        f"{name}: !!opencv-matrix",
        f"{_INDENT}rows: {array.shape[0]}",
        f"{_INDENT}cols: {array.shape[1]}",
        f"{_INDENT}dt: {dt}",
        *_wrap_items(items, _DATA_PREFIX, " " * len(_DATA_PREFIX), " ]"),
    ]


def _check_key(key: object) -> str:
    if not isinstance(key, str) or not _KEY_RE.match(key):
        raise ValueError(f"OpenCV YAML keys must match {_KEY_RE.pattern}, got {key!r}")
    return key


def _entry_lines(key: str, value: object, indent: str) -> list[str]:
    if isinstance(value, np.ndarray):
        if indent:
            raise ValueError(f"{key}: matrices are written at the top level only")
        return _matrix_lines(key, value)
    if isinstance(value, Mapping):
        lines = [f"{indent}{key}:"]
        for sub_key, sub_value in value.items():
            lines += _entry_lines(_check_key(sub_key), sub_value, indent + _INDENT)
        return lines
    if isinstance(value, (list, tuple)):
        items = [_format_scalar(v) for v in value]
        prefix = f"{indent}{key}: [ "
        return _wrap_items(items, prefix, " " * len(prefix), " ]")
    return [f"{indent}{key}: {_format_scalar(value)}"]


def write_opencv_yaml(path: str | os.PathLike[str], entries: Mapping[str, object]) -> None:
    """Write entries as OpenCV FileStorage YAML in the seed's Appendix A layout, atomically.

    Parameters
    ----------
    path
        Target file; it is replaced only once the whole file has been written.
    entries
        Top-level key → value, written in order. Values may be numpy arrays of shape
        ``(rows, cols)`` or ``(n,)`` (written as ``(n, 1)``, as OpenCV does) with dtype
        uint8, int8, uint16, int16, int32, float32 or float64; ints, floats, strings
        (always double-quoted); sequences of those (a flow list such as
        ``imageSize: [ 640, 480 ]``); and mappings of those (nested maps).

    Raises
    ------
    ValueError
        A key that OpenCV cannot store, an unsupported dtype or shape.
    TypeError
        A value of an unsupported type (e.g. ``bool``, ``None``).
    """
    lines = ["%YAML:1.0"]
    for key, value in entries.items():
        lines += _entry_lines(_check_key(key), value, "")
    text = "\n".join(lines) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
