"""The FMU state of a binding as bytes: a data-only format (JSON with arrays as
base64 of their little-endian bytes, a versioned header and a checksum), so that
deserializing never runs code; and the checks a state passes before a binding
restores it (:func:`check_state`).  No pythonfmu import here."""
from __future__ import annotations

import base64
import hashlib
import json
import math

import numpy as np

from sbcontrol_core.base import SbcontrolError

__all__ = ["STATE_FORMAT", "encode_state", "decode_state", "state_from_bytes", "check_state",
           "StateBytes"]

STATE_FORMAT = 3            # version of the serialized FMU state (data only, no pickle)
_STATE_MAGIC = "sbcontrol-fmu-state"


def check_state(state, model_key, values_shape, derivatives_shape) -> None:
    """Raise :class:`SbcontrolError` unless ``state`` is a decoded state of the model
    ``model_key`` with values and derivatives of the given shapes."""
    if isinstance(state, dict) and "invalid" in state:    # undecodable bytes
        raise SbcontrolError(str(state["invalid"]))
    if not isinstance(state, dict) or state.get("model") != model_key:
        owner = state.get("model") if isinstance(state, dict) else type(state).__name__
        raise SbcontrolError(f"FMU state of {owner!r} does not belong to {model_key}")
    if np.shape(state.get("values")) != tuple(values_shape):
        raise SbcontrolError("FMU state has the wrong number of values")
    if np.shape(state.get("derivatives")) != tuple(derivatives_shape):
        raise SbcontrolError("FMU state has the wrong number of derivatives")


def _encode(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf" or obj.dtype.byteorder == ">":
            raise SbcontrolError(f"cannot serialize an array of dtype {obj.dtype}")
        arr = np.ascontiguousarray(obj)
        return {"__nd__": arr.dtype.str, "shape": list(arr.shape),
                "data": base64.b64encode(arr.tobytes()).decode("ascii")}
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise SbcontrolError("state dictionaries must have string keys")
        return {"__dict__": {k: _encode(v) for k, v in obj.items()}}
    if isinstance(obj, (list, tuple)):
        return {"__list__": [_encode(v) for v in obj], "tuple": isinstance(obj, tuple)}
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else {"__float__": repr(f)}
    if obj is None or isinstance(obj, str):
        return obj
    raise SbcontrolError(f"cannot serialize a {type(obj).__name__} in an FMU state")


_ALLOWED_DTYPES = {"<f8", "<f4", "<i8", "<i4", "<u8", "<u4", "|b1", "|u1", "|i1", "<i2", "<u2"}


def _decode(obj, depth=0):
    if depth > 32:
        raise SbcontrolError("FMU state nested too deeply")
    if isinstance(obj, dict):
        if "__nd__" in obj:
            dtype = obj["__nd__"]
            if dtype not in _ALLOWED_DTYPES:
                raise SbcontrolError(f"FMU state: dtype {dtype!r} not allowed")
            shape = tuple(int(n) for n in obj["shape"])
            if any(n < 0 for n in shape):
                raise SbcontrolError("FMU state: negative array shape")
            raw = base64.b64decode(obj["data"].encode("ascii"), validate=True)
            arr = np.frombuffer(raw, dtype=np.dtype(dtype))
            if arr.size != int(np.prod(shape)):
                raise SbcontrolError("FMU state: array size does not match its shape")
            return arr.reshape(shape).copy()
        if "__dict__" in obj:
            return {str(k): _decode(v, depth + 1) for k, v in obj["__dict__"].items()}
        if "__list__" in obj:
            items = [_decode(v, depth + 1) for v in obj["__list__"]]
            return tuple(items) if obj.get("tuple") else items
        if "__float__" in obj:
            text = obj["__float__"]
            if text not in ("nan", "inf", "-inf"):
                raise SbcontrolError("FMU state: bad float")
            return float(text)
        raise SbcontrolError("FMU state: unknown object")
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise SbcontrolError("FMU state: unknown value")


def encode_state(state: dict) -> bytes:
    """Serialize an FMU state: a JSON document (versioned header, arrays as base64 of
    their little-endian bytes).  Data only: decoding never runs code."""
    doc = {"magic": _STATE_MAGIC, "format": STATE_FORMAT, "state": _encode(state)}
    body = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    return hashlib.sha256(body).hexdigest().encode("ascii") + b"\n" + body


def state_from_bytes(data, where: str) -> dict:
    """:func:`decode_state`, or a marker that :meth:`Binding.set_state` rejects with the
    reason logged (pythonfmu calls the deserializer without an instance to log to)."""
    try:
        return decode_state(data)
    except Exception as exc:
        return {"invalid": f"{where}: {exc}"}


def decode_state(data) -> dict:
    """Inverse of :func:`encode_state`; raises SbcontrolError on anything else."""
    try:
        data = bytes(data)
        digest, _, body = data.partition(b"\n")
        if hashlib.sha256(body).hexdigest().encode("ascii") != digest:
            raise SbcontrolError("FMU state bytes are truncated or corrupted (checksum)")
        doc = json.loads(body.decode("utf-8"))
    except SbcontrolError:
        raise
    except Exception as exc:
        raise SbcontrolError(f"FMU state bytes are not an sbcontrol FMU state ({exc})") from None
    if not isinstance(doc, dict) or doc.get("magic") != _STATE_MAGIC:
        raise SbcontrolError("FMU state bytes are not an sbcontrol FMU state")
    if doc.get("format") != STATE_FORMAT:
        raise SbcontrolError(f"FMU state format {doc.get('format')} is not supported "
                             f"(expected {STATE_FORMAT})")
    state = _decode(doc.get("state"))
    if not isinstance(state, dict):
        raise SbcontrolError("FMU state bytes are not an sbcontrol FMU state")
    return state




class StateBytes:
    """Mixin of the adapters: the serialized FMU state in the data-only format
    (pythonfmu and pythonfmu3 call these two on the class)."""

    #: the FMI function a rejected state is logged under
    DESERIALIZE = "DeserializeFMUState"

    @staticmethod
    def _fmu_state_to_bytes(state):
        return encode_state(state)

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        return state_from_bytes(data, cls.DESERIALIZE)
