#!/usr/bin/env python3
"""Writes what the fuzz targets start from (fuzz/README.md):

  fuzz/layouts/<target>/   minimal valid folders of the folder formats; a target copies its layout
                           once and puts each input in place of one file of it
  fuzz/corpus/<target>/    small valid seed inputs, one format each (binary ones built here byte by byte)
  fuzz/dicts/<target>.dict libFuzzer dictionaries: the keys and keywords of each format

Standard library only, and deterministic: rerun it after changing it (python3 fuzz/make_seeds.py).
Layouts and dictionaries are rewritten whole; in corpus/ only the files written here are replaced,
so inputs added by hand (e.g. a minimised finding kept as a regression seed) stay.
"""

import collections
import io
import json
import math
import pickle
import re
import shutil
import struct
import sys
import types
import zipfile
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
CHECKOUT = HERE.parent


def write(path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data if isinstance(data, (bytes, bytearray)) else data.encode())


def seed(target, name, data):
    write(HERE / "corpus" / target / name, data)


def layout(target, relative, data):
    write(HERE / "layouts" / target / relative, data)


def jdump(value):
    return json.dumps(value, indent=1) + "\n"


# ---- geometry helpers --------------------------------------------------------------------------------

def rot_z(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]


def rigid(r, t):
    return [r[0] + [t[0]], r[1] + [t[1]], r[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def flat(m):
    return [v for row in m for v in row]


IDENTITY4 = rigid([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [0.0, 0.0, 0.0])
# OpenCV camera looking along the ego x axis (x right = -y ego, y down = -z ego, z forward = x ego).
FRONT_CAM = [[0.0, 0.0, 1.0, 1.7], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.5], [0.0, 0.0, 0.0, 1.0]]
LEFT_CAM = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5], [0.0, -1.0, 0.0, 1.5], [0.0, 0.0, 0.0, 1.0]]


# ---- PNG ---------------------------------------------------------------------------------------------

def png(width, height, bit_depth, color_type, rows, palette=None):
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + r for r in rows)
    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0))
    if palette is not None:
        out += chunk(b"PLTE", palette)
    return out + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def rgb_png(width=8, height=6, shift=0):
    rows = [bytes(v for x in range(width) for v in ((x * 31 + shift) % 256, (y * 41 + shift) % 256, 128))
            for y in range(height)]
    return png(width, height, 8, 2, rows)


def depth_png16(width=8, height=6):
    rows = [b"".join(struct.pack(">H", (0 if (x + y) % 5 == 0 else 256 * (x + 1) + 17 * y)) for x in range(width))
            for y in range(height)]
    return png(width, height, 16, 0, rows)


# ---- safetensors ---------------------------------------------------------------------------------------

def safetensors(tensors, metadata=None):
    header, data = {}, b""
    if metadata:
        header["__metadata__"] = metadata
    for name, dtype, shape, raw in tensors:
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [len(data), len(data) + len(raw)]}
        data += raw
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # the data region starts 8-byte aligned, as the official writer does
    return struct.pack("<Q", len(text)) + text + data


def f32(*values):
    return struct.pack("<%df" % len(values), *values)


def make_safetensors():
    t = "safetensors"
    seed(t, "one_f32.safetensors", safetensors([("weight", "F32", [2, 3], f32(1, 2, 3, 4, 5, 6))]))
    seed(t, "dtypes.safetensors", safetensors([
        ("a.f64", "F64", [2], struct.pack("<2d", 1.5, -2.0)),
        ("b.f16", "F16", [3], struct.pack("<3H", 0x3C00, 0xC000, 0x7BFF)),
        ("c.bf16", "BF16", [1, 2], struct.pack("<2H", 0x3F80, 0x4000)),
        ("d.i64", "I64", [2], struct.pack("<2q", -1, 1 << 40)),  # at offset 26: unaligned, copied
        ("e.i32", "I32", [1], struct.pack("<i", 7)),
        ("f.i16", "I16", [2], struct.pack("<2h", -3, 3)),
        ("g.i8", "I8", [3], struct.pack("<3b", -1, 0, 1)),
        ("h.u8", "U8", [4], bytes([0, 1, 254, 255])),
        ("i.bool", "BOOL", [2], bytes([0, 1])),
    ], {"format": "pt", "note": "all dtypes"}))
    seed(t, "scalar_and_empty.safetensors", safetensors([("s", "F32", [], f32(3.25)), ("e", "F32", [0, 4], b"")]))
    seed(t, "prediction.safetensors", safetensors([
        ("frame_index", "I64", [1], struct.pack("<q", 0)),
        ("depth", "F32", [1, 1, 2, 2], f32(1, 2, 3, 4)),
        ("points", "F32", [1, 1, 2, 2, 3], f32(*range(12))),
        ("cam_from_ref", "F32", [1, 1, 4, 4], f32(*flat(IDENTITY4))),
        ("depth_conf", "F32", [1, 1, 2, 2], f32(1, 1, 1, 1)),
    ], {"format": "trig-predictions"}))
    seed(t, "rng.safetensors", safetensors([("cpu", "U8", [16], bytes(range(16)))]))


# ---- pickles: fake torch / numpy modules, so that the standard pickler writes their globals ----------

def fake_global(module, name, obj=None):
    parts = module.split(".")
    for i in range(1, len(parts) + 1):
        sys.modules.setdefault(".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
    if obj is None:
        obj = type(name, (), {})
    obj.__module__, obj.__qualname__, obj.__name__ = module, name, name
    setattr(sys.modules[module], name, obj)
    return obj


def fake_function(module, name):
    def f(*args):
        raise AssertionError("never called")
    return fake_global(module, name, f)


REBUILD_V2 = fake_function("torch._utils", "_rebuild_tensor_v2")
REBUILD_V3 = fake_function("torch._utils", "_rebuild_tensor_v3")
REBUILD_PARAMETER = fake_function("torch._utils", "_rebuild_parameter")
FLOAT_STORAGE = fake_global("torch", "FloatStorage")
LONG_STORAGE = fake_global("torch", "LongStorage")
DOUBLE_STORAGE = fake_global("torch", "DoubleStorage")
UNTYPED_STORAGE = fake_global("torch", "UntypedStorage")
TORCH_FLOAT32 = fake_global("torch", "float32")

NP_RECONSTRUCT = fake_function("numpy.core.multiarray", "_reconstruct")
NP_SCALAR = fake_function("numpy.core.multiarray", "scalar")
NP_FROMBUFFER = fake_function("numpy.core.numeric", "_frombuffer")
NP_NDARRAY = fake_global("numpy", "ndarray")
NP_DTYPE = fake_global("numpy", "dtype")


class Storage:
    def __init__(self, cls, key, numel):
        self.cls, self.key, self.numel = cls, key, numel


class Tensor:
    def __init__(self, storage, offset, size, stride, dtype=None):
        self.storage, self.offset, self.size, self.stride, self.dtype = storage, offset, size, stride, dtype

    def __reduce__(self):
        args = (self.storage, self.offset, tuple(self.size), tuple(self.stride), False, collections.OrderedDict())
        if self.dtype is not None:
            return (REBUILD_V3, args + (self.dtype,))
        return (REBUILD_V2, args)


class Parameter:
    def __init__(self, tensor):
        self.tensor = tensor

    def __reduce__(self):
        return (REBUILD_PARAMETER, (self.tensor, True, collections.OrderedDict()))


class CheckpointPickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", obj.cls, obj.key, "cpu", obj.numel)
        return None


def checkpoint_pickle(value):
    out = io.BytesIO()
    CheckpointPickler(out, protocol=2).dump(value)
    return out.getvalue()


def zip_archive(members, compress=False):
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for name, data in members:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
            z.writestr(info, data)
    return out.getvalue()


def torch_zip(pkl, storages, prefix="archive"):
    members = [(prefix + "/data.pkl", pkl), (prefix + "/byteorder", b"little")]
    members += [(prefix + "/data/" + key, raw) for key, raw in storages]
    members.append((prefix + "/version", b"3\n"))
    return zip_archive(members)


def make_torch_checkpoint():
    t = "torch_checkpoint"
    weight = Storage(FLOAT_STORAGE, "0", 6)
    counts = Storage(LONG_STORAGE, "1", 4)
    sd = collections.OrderedDict([
        ("layer.weight", Tensor(weight, 0, [2, 3], [3, 1])),
        ("layer.weight_t", Tensor(weight, 0, [3, 2], [1, 3])),  # a view sharing the storage
        ("layer.bias", Tensor(weight, 4, [2], [1])),
        ("counts", Tensor(counts, 1, [3], [1])),
    ])
    sd._metadata = collections.OrderedDict([("", {"version": 1}), ("layer", {"version": 1})])
    storages = [("0", f32(*range(6))), ("1", struct.pack("<4q", 1, 2, 3, 4))]
    seed(t, "state_dict.pt", torch_zip(checkpoint_pickle(sd), storages))
    nested = {"model": collections.OrderedDict([("w", Parameter(Tensor(weight, 0, [6], [1])))]), "epoch": 3,
              "optimizer": {"lr": 0.001}}
    seed(t, "wrapped_model.pt", torch_zip(checkpoint_pickle(nested), storages[:1], prefix="wrapped_model"))
    scalar = collections.OrderedDict([("s", Tensor(Storage(DOUBLE_STORAGE, "0", 1), 0, [], []))])
    seed(t, "scalar.pt", torch_zip(checkpoint_pickle(scalar), [("0", struct.pack("<d", 2.5))]))
    # data.pkl programs alone: the target builds the archive (storages 0..3: 64, 256, 8 and 0 bytes).
    seed(t, "raw_state_dict.pkl", checkpoint_pickle(collections.OrderedDict([
        ("a", Tensor(Storage(FLOAT_STORAGE, "0", 16), 0, [4, 4], [4, 1])),
        ("b", Tensor(Storage(LONG_STORAGE, "1", 32), 2, [3], [2])),
        ("c", Tensor(Storage(DOUBLE_STORAGE, "2", 1), 0, [], [])),
        ("d", Tensor(Storage(FLOAT_STORAGE, "3", 0), 0, [0, 5], [5, 1])),
    ])))
    seed(t, "raw_v3_untyped.pkl", checkpoint_pickle(collections.OrderedDict([
        ("x", Tensor(Storage(UNTYPED_STORAGE, "1", 256), 8, [8, 2], [2, 1], dtype=TORCH_FLOAT32)),
    ])))
    seed(t, "raw_parameters.pkl", checkpoint_pickle({"state_dict": {"block": {
        "w": Parameter(Tensor(Storage(FLOAT_STORAGE, "0", 16), 0, [2, 8], [8, 1])),
        "b": Tensor(Storage(FLOAT_STORAGE, "0", 16), 14, [2], [1])}}}))


class Dtype:
    def __init__(self, descr):
        self.order, self.name = (descr[0], descr[1:]) if descr[0] in "<>|=" else ("|", descr)

    def __reduce__(self):
        return (NP_DTYPE, (self.name, False, True), (3, self.order, None, None, None, -1, -1, 0))


class NdArray:
    """numpy's protocol-2 form: _reconstruct(ndarray, (0,), b'b') + BUILD (1, shape, dtype, fortran, data)."""

    def __init__(self, shape, descr, data, fortran=False):
        self.shape, self.dtype, self.data, self.fortran = tuple(shape), Dtype(descr), data, fortran

    def __reduce__(self):
        return (NP_RECONSTRUCT, (NP_NDARRAY, (0,), b"b"), (1, self.shape, self.dtype, self.fortran, self.data))


class FromBuffer:
    """numpy's protocol-5 form: _frombuffer(buffer, dtype, shape, order)."""

    def __init__(self, shape, descr, data, order="C"):
        self.shape, self.dtype, self.data, self.order = tuple(shape), Dtype(descr), bytearray(data), order

    def __reduce__(self):
        return (NP_FROMBUFFER, (self.data, self.dtype, self.shape, self.order))


class NpScalar:
    def __init__(self, descr, data):
        self.dtype, self.data = Dtype(descr), data

    def __reduce__(self):
        return (NP_SCALAR, (self.dtype, self.data))


def f64s(values):
    return struct.pack("<%dd" % len(values), *values)


def array(rows, mode):
    """A float64 matrix (list of rows) or vector as numpy would pickle it in `mode`."""
    is_matrix = isinstance(rows[0], list)
    values = flat(rows) if is_matrix else list(rows)
    shape = (len(rows), len(rows[0])) if is_matrix else (len(rows),)
    if mode == "list":
        return rows
    if mode == "reconstruct":
        return NdArray(shape, "<f8", f64s(values))
    return FromBuffer(shape, "<f8", f64s(values))


def dumps(value, protocol):
    return pickle.dumps(value, protocol=protocol)


def hand_pickle():
    """Opcodes the standard pickler no longer writes (INT, BINSTRING, SHORT_BINSTRING, LIST, DICT, TUPLE...)."""
    p = b"\x80\x02(" + b"I42\n" + b"I-7\n" + b"I01\n" + b"U\x03abc" + b"T\x05\x00\x00\x00hello" + b"N\x88\x89"
    p += b"G" + struct.pack(">d", 1.5) + b"J" + struct.pack("<i", -100000) + b"M\x34\x12"
    p += b"\x8a\x09" + (2 ** 63 - 1).to_bytes(9, "little", signed=True) + b"\x8b\x02\x00\x00\x00\xff\x7f"
    p += b"t" + b"q\x00" + b"0"                            # TUPLE, BINPUT 0, POP
    p += b"(" + b"X\x01\x00\x00\x00k" + b"h\x00" + b"d"      # {'k': memo 0} by DICT
    p += b"\x94" + b"2" + b"0"                              # MEMOIZE, DUP, POP
    p += b"(K\x01l0" + b"(K\x021"                           # LIST + POP, POP_MARK
    return p + b"."


def make_pickle():
    t = "pickle"
    arrays = [
        NdArray((2, 3), "<f8", f64s([1, 2, 3, 4, 5, 6])),
        NdArray((3,), "<f4", f32(0.5, 1.5, 2.5)),
        NdArray((2, 2), "<i8", struct.pack("<4q", 1, 2, 3, 4), fortran=True),
        NdArray((2,), "<U3", "ab\0cde".encode("utf-32-le")),
        NdArray((2,), "|b1", b"\x01\x00"),
        NdArray((2,), "|O", ["x", "yz"]),
        NdArray((2,), ">f8", struct.pack(">2d", 1.0, -1.0)),
        NdArray((2,), "<f2", struct.pack("<2H", 0x3C00, 0x7C00)),
        NpScalar("<f8", f64s([3.5])),
    ]
    seed(t, "numpy_reconstruct_p2.pkl", dumps(arrays, 2))
    seed(t, "numpy_frombuffer_p5.pkl", dumps({"points": FromBuffer((2, 3), "<f4", f32(*range(6))),
                                              "fortran": FromBuffer((2, 2), "<f8", f64s([1, 2, 3, 4]), "F"),
                                              "scalar": NpScalar("<i8", struct.pack("<q", 9))}, 5))
    shared = [1, 2]
    seed(t, "values_p4.pkl", dumps({"a": shared, "b": shared, "c": (1, 2.5, "x"), "d": b"\x00\x01",
                                    "e": None, "f": True, "g": 2 ** 40, "h": -(2 ** 62), "i": "\u00e9\u4e2d" * 3,
                                    "j": "y" * 300, "k": (), "l": {}, "m": [[[]]], "n": (1,), "o": (1, 2, 3),
                                    1: "int key", (1, 2): "tuple key", "rows": [[1.0, 2.0], [3.0, 4.0]]}, 4))
    seed(t, "values_p3.pkl", dumps([b"x" * 300, b"ab", -1, 255, 65535, 2 ** 31, 1.0e-300], 3))
    seed(t, "opcodes.pkl", hand_pickle())


OPENSCENE_CAMERAS = ["CAM_F0", "CAM_B0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2"]


def openscene_frame(i, mode, scene="log0-scene-0000", scene_token="st0", quaternions=False, distortion=None):
    cams = {}
    for k, name in enumerate(OPENSCENE_CAMERAS):
        yaw = k * math.pi / 4
        cams[name] = {
            "data_path": "log0/%s/%06d.jpg" % (name, i),
            "sensor2lidar_rotation": array(rot_z(yaw), mode),
            "sensor2lidar_translation": array([0.1 * k, 0.0, 1.5], mode),
            "cam_intrinsic": array([[1000.0, 0.0, 960.0], [0.0, 1000.0, 540.0], [0.0, 0.0, 1.0]], mode),
            "distortion": array(distortion or [0.0, 0.0, 0.0, 0.0, 0.0], mode),
        }
    frame = {"token": "tok%d" % i, "frame_idx": i, "timestamp": 1000000 + 500000 * i, "log_name": "log0",
             "log_token": "lt0", "scene_name": scene, "scene_token": scene_token,
             "lidar_path": "log0/MergedPointCloud/%06d.pcd" % i, "cams": cams}
    if quaternions:
        frame["ego2global_translation"] = array([100.0 + i, 200.0, 0.0], mode)
        frame["ego2global_rotation"] = array([math.cos(0.1), 0.0, 0.0, math.sin(0.1)], mode)
        frame["lidar2ego_translation"] = array([0.0, 0.0, 1.8], mode)
        frame["lidar2ego_rotation"] = array([1.0, 0.0, 0.0, 0.0], mode)
    else:
        frame["ego2global"] = array(rigid(rot_z(0.2), [100.0 + i, 200.0, 0.0]), mode)
        frame["lidar2ego"] = array(rigid(rot_z(0.0), [0.0, 0.0, 1.8]), mode)
    return frame


def make_openscene():
    t = "openscene_pickle"
    seed(t, "log_p2_reconstruct.pkl", dumps([openscene_frame(i, "reconstruct") for i in range(2)], 2))
    seed(t, "log_p5_frombuffer.pkl", dumps([openscene_frame(i, "frombuffer", quaternions=True,
                                                            distortion=[-0.02, 0.001, 0.0005, -0.0003, 0.0])
                                            for i in range(2)], 5))
    seed(t, "log_p4_lists_two_scenes.pkl", dumps([openscene_frame(0, "list", "s-a", "ta"),
                                                  openscene_frame(1, "list", "s-b", "tb")], 4))


# ---- YAML --------------------------------------------------------------------------------------------

def make_config():
    t = "config_yaml"
    seed(t, "model.yaml", "model:\n  name: tiny\n  embed_dim: 64\n  depth: 4\n  num_heads: 2\n  rig_layers: [0, 3]\n"
                          "  backbone: {depth: 2, num_heads: 2, frozen: true}\n  camera_head: {trunk_depth: 1, num_heads: 2}\n"
                          "  dpt: {features: 32, out_channels: [16, 32, 64, 64], layers: [0, 1, 2, 3]}\n")
    seed(t, "train_with_bases.yaml", "_base_: [../model/tiny.yaml, ../data/synthetic.yaml]\n"
                                     "model:\n  backbone: {frozen: false}\n"
                                     "val_data:\n  datasets:\n    - {type: prepared, root: val, weight: 1.0}\n"
                                     "  clip: {frames: 2, frame_stride: 1}\n"
                                     "train:\n  steps: 150\n  batch_size: 1\n  log_every: 10\n  val_every: 50\n"
                                     "  optim: {lr: 1.0e-3}\n  distributed: {zero1: false, bucket_mb: 25, timeout_s: 300}\n")
    seed(t, "model_base.yaml", "_base_: trig_large.yaml\nmodel:\n  name: small\n  depth: 8\n")
    seed(t, "data.yaml", "data:\n  seed: 1\n  datasets:\n    - {type: nuscenes, root: /data/nuscenes, split: val.txt, weight: 2.0, max_scenes: 3}\n"
                         "    - type: kitti\n      root: /data/kitti\n      weight: 1.0\n"
                         "  clip: {frames: 4, frame_stride: 1, clip_stride: 0, cameras: [CAM_FRONT]}\n"
                         "  resize: {width: 518, height: 294}\n  jitter: {probability: 0.5, brightness: 0.3}\n"
                         "  loader: {workers: 2, prefetch: 4, skip_bad_samples: true}\n")
    seed(t, "eval.yaml", "eval:\n  benchmark: kitti\n  type: prepared\n  root: prepared/kitti\n  clip_frames: 16\n"
                         "  frame_stride: 1\n  cameras: []\n  align: sim3\n  min_depth: 1.0\n  max_ray_depth: 100.0\n"
                         "  auc_thresholds: [5, 10, 15, 30]\n  resize: {width: 518, height: 154, patch_size: 14}\n")
    seed(t, "anchors.yaml", "defaults: &small {depth: 2, num_heads: 2}\nmodel:\n  backbone: *small\n  init_values: .nan\n"
                            "train: {seed: -1, bf16: no, init: ~, plot: 'true'}\n")


def rig_yaml(frames=True, cameras=2):
    text = "dataset: mine\nscene: my_drive\nfps: 2.0\ncameras:\n"
    text += ("  - name: CAM_FRONT\n    K: [[5.0, 0, 4.0], [0, 5.0, 3.0], [0, 0, 1]]\n"
             "    ego_from_cam: [[0, 0, 1, 1.7], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1]]\n")
    if cameras > 1:
        text += ("  - name: CAM_LEFT\n    K: [[5.0, 0.1, 4.0], [0, 5.5, 3.0], [0, 0, 1]]\n"
                 "    ego_from_cam: [[1, 0, 0, 0], [0, 0, 1, 0.5], [0, -1, 0, 1.5], [0, 0, 0, 1]]\n")
    if frames:
        text += ("frames:\n  - {timestamp_us: 0, world_from_ego: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}\n"
                 "  - {timestamp_us: 500000, world_from_ego: [[1, 0, 0, 2.5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}\n")
    return text


def make_rig():
    t = "rig_yaml"
    layout(t, "rig.yaml", rig_yaml())
    for cam in ("CAM_FRONT", "CAM_LEFT"):
        for k in range(2):
            layout(t, "images/%s/%04d.png" % (cam, k), rgb_png(shift=40 * k))
    seed(t, "rig.yaml", rig_yaml())
    seed(t, "rig_no_frames.yaml", rig_yaml(frames=False))
    seed(t, "rig_one_camera.yaml", rig_yaml(frames=False, cameras=1))


# ---- JSON formats ------------------------------------------------------------------------------------

def scene_json(depth=True):
    cameras = [
        {"name": "CAM_FRONT", "width": 8, "height": 6, "K": [[5.0, 0.0, 4.0], [0.0, 5.0, 3.0], [0.0, 0.0, 1.0]],
         "ego_from_cam": FRONT_CAM},
        {"name": "CAM_LEFT", "width": 8, "height": 6, "K": [[5.0, 0.1, 4.0], [0.0, 5.5, 3.0], [0.0, 0.0, 1.0]],
         "ego_from_cam": LEFT_CAM},
    ]
    frames = []
    for k in range(2):
        frame = {"timestamp_us": 500000 * k, "world_from_ego": rigid(rot_z(0.1 * k), [2.5 * k, 0.0, 0.0]),
                 "images": ["images/CAM_FRONT/%06d.jpg" % k, "images/CAM_LEFT/%06d.jpg" % k]}
        frame["depth"] = ["depth/CAM_FRONT/%06d.png" % k, None] if depth and k == 0 else None
        frames.append(frame)
    return {"format": "trig-scene", "version": 1, "dataset": "synthetic", "scene": "scene_0000", "cameras": cameras,
            "frames": frames, "extra": {"note": "extra keys are allowed"}}


def make_scene_json():
    t = "scene_json"
    layout(t, "scene.json", jdump(scene_json()))
    for k in range(2):
        for cam in ("CAM_FRONT", "CAM_LEFT"):
            layout(t, "images/%s/%06d.jpg" % (cam, k), rgb_png(shift=k))
    layout(t, "depth/CAM_FRONT/000000.png", depth_png16())
    seed(t, "scene.json", jdump(scene_json()))
    seed(t, "scene_no_depth.json", json.dumps(scene_json(depth=False), separators=(",", ":")))


NUSCENES_CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_RIGHT", "CAM_BACK_LEFT"]


def quat_z(yaw):
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def nuscenes_tables():
    channels = NUSCENES_CAMERAS + ["LIDAR_TOP"]
    sensor = [{"token": "sensor_" + c, "channel": c, "modality": "lidar" if c == "LIDAR_TOP" else "camera"}
              for c in channels]
    calibrated = []
    for k, c in enumerate(channels):
        lidar = c == "LIDAR_TOP"
        calibrated.append({
            "token": "calib_" + c, "sensor_token": "sensor_" + c, "translation": [1.0, 0.1 * k, 1.5],
            "rotation": [1.0, 0.0, 0.0, 0.0] if lidar else [0.5, -0.5, 0.5, -0.5],
            "camera_intrinsic": [] if lidar else [[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]]})
    scene = [{"token": "scene_0", "log_token": "log_0", "nbr_samples": 2, "first_sample_token": "sample_0",
              "last_sample_token": "sample_1", "name": "scene-0001", "description": "two keyframes"}]
    sample = [{"token": "sample_%d" % i, "timestamp": 1532402927647951 + 500000 * i, "prev": "sample_0" if i else "",
               "next": "" if i else "sample_1", "scene_token": "scene_0"} for i in range(2)]
    sample_data, ego_pose = [], []
    for i in range(2):
        base = 1532402927600000 + 500000 * i
        ego_pose.append({"token": "ego_%d" % i, "timestamp": base, "rotation": quat_z(0.1 * i),
                         "translation": [411.3 + 4.0 * i, 1180.9, 0.0]})
        for k, c in enumerate(channels):
            lidar = c == "LIDAR_TOP"
            sample_data.append({
                "token": "sd_%d_%s" % (i, c), "sample_token": "sample_%d" % i, "ego_pose_token": "ego_%d" % i,
                "calibrated_sensor_token": "calib_" + c, "timestamp": base + 1000 * k,
                "fileformat": "pcd" if lidar else "jpg", "is_key_frame": True,
                "height": 0 if lidar else 900, "width": 0 if lidar else 1600,
                "filename": ("samples/%s/%d.pcd.bin" if lidar else "samples/%s/%d.jpg") % (c, i),
                "prev": "", "next": ""})
    sample_data.append({"token": "sweep_0", "sample_token": "sample_0", "ego_pose_token": "ego_0",
                        "calibrated_sensor_token": "calib_CAM_FRONT", "timestamp": 1532402927650000, "fileformat": "jpg",
                        "is_key_frame": False, "height": 900, "width": 1600, "filename": "sweeps/CAM_FRONT/0.jpg",
                        "prev": "", "next": ""})
    log = [{"token": "log_0", "logfile": "n015-2018-07-24-11-22-45+0800", "vehicle": "n015",
            "date_captured": "2018-07-24", "location": "singapore-onenorth"}]
    return {"sensor": sensor, "calibrated_sensor": calibrated, "scene": scene, "sample": sample,
            "sample_data": sample_data, "ego_pose": ego_pose, "log": log}


def make_nuscenes():
    t = "nuscenes_json"
    for name, table in nuscenes_tables().items():
        layout(t, "v1.0-mini/%s.json" % name, jdump(table))
        seed(t, "%s.json" % name, jdump(table))
        for record in table:
            if "filename" in record and record["filename"].startswith("samples/"):
                layout(t, record["filename"], b"")  # only their existence is checked


def dgp_pose(yaw, t):
    q = quat_z(yaw)
    return {"rotation": {"qw": q[0], "qx": q[1], "qy": q[2], "qz": q[3]},
            "translation": {"x": t[0], "y": t[1], "z": t[2]}}


def ddad_files(samples=2):
    dataset = {"metadata": {"name": "fuzz", "version": "1", "description": "minimal DGP scene dataset"},
               "scene_splits": {"0": {"filenames": ["scene_000/scene_0000.json"]},
                                "1": {"filenames": ["scene_000/scene_0000.json"]}}}
    data, sample_list = [], []
    for i in range(samples):
        stamp = "2020-01-01T00:00:%02d.%06dZ" % (i // 10, 100000 * (i % 10))
        data.append({"id": {"name": "CAMERA_01", "timestamp": stamp, "index": "0", "log": "log"}, "key": "cam_%d" % i,
                     "datum": {"image": {"filename": "rgb/CAMERA_01/%d.jpg" % i, "width": 8, "height": 6, "channels": 3,
                                         "pose": dgp_pose(0.05 * i, [10.0 + i, 5.0, 1.6]), "annotations": {},
                                         "metadata": {}}},
                     "next_key": "", "prev_key": ""})
        data.append({"id": {"name": "LIDAR", "timestamp": stamp, "index": "0", "log": "log"}, "key": "lidar_%d" % i,
                     "datum": {"point_cloud": {"filename": "point_cloud/LIDAR/%d.npz" % i,
                                               "point_format": ["X", "Y", "Z", "INTENSITY"], "point_fields": [],
                                               "pose": dgp_pose(0.05 * i, [10.0 + i, 5.0, 1.8]), "annotations": {},
                                               "metadata": {}}},
                     "next_key": "", "prev_key": ""})
        sample_list.append({"id": {"timestamp": stamp, "index": str(i), "log": "log", "name": ""},
                            "calibration_key": "c0", "datum_keys": ["cam_%d" % i, "lidar_%d" % i], "metadata": {}})
    scene = {"name": "scene_000", "description": "", "log": "log", "samples": sample_list, "data": data,
             "metadata": {}, "ontologies": {}}
    calibration = {"names": ["CAMERA_01", "LIDAR"],
                   "intrinsics": [{"fx": 5.0, "fy": 5.0, "cx": 4.0, "cy": 3.0, "skew": 0.0, "k1": -0.01, "p1": 0.001,
                                   "fisheye": False},
                                  {"fx": 0.0, "fy": 0.0, "cx": 0.0, "cy": 0.0, "skew": 0.0}],
                   "extrinsics": [{"rotation": {"qw": 0.5, "qx": -0.5, "qy": 0.5, "qz": -0.5},
                                   "translation": {"x": 1.5, "y": 0.0, "z": 1.6}},
                                  dgp_pose(0.0, [0.0, 0.0, 1.8])]}
    return dataset, scene, calibration


def make_ddad():
    t = "ddad_json"
    dataset, scene, calibration = ddad_files()
    layout(t, "ddad.json", jdump(dataset))
    layout(t, "scene_000/scene_0000.json", jdump(scene))
    layout(t, "scene_000/calibration/c0.json", jdump(calibration))
    for i in range(2):
        layout(t, "scene_000/rgb/CAMERA_01/%d.jpg" % i, b"")  # only their existence is checked
        layout(t, "scene_000/point_cloud/LIDAR/%d.npz" % i, b"")
    seed(t, "ddad.json", jdump(dataset))
    seed(t, "scene_0000.json", jdump(scene))
    seed(t, "calibration_c0.json", jdump(calibration))
    seed(t, "scene_one_sample.json", json.dumps(ddad_files(samples=1)[1], separators=(",", ":")))


def trainer_state(**changes):
    state = {"format_version": 1, "step": 7, "samples": 14, "skipped_steps": 0, "nonfinite_in_a_row": 0,
             "total_steps": 100, "world_size": 1, "zero1": False, "optimizer_shards": 1, "elapsed_seconds": 12.5}
    state.update(changes)
    return jdump(state)


def make_trainer_state():
    t = "trainer_state_json"
    folder = "step_00000007/"
    layout(t, folder + "trainer_state.json", trainer_state())
    layout(t, folder + "model.safetensors", safetensors([("w", "F32", [2, 2], f32(1, 2, 3, 4)), ("b", "F32", [2], f32(0, 1))],
                                                        {"format": "trig-checkpoint"}))
    layout(t, folder + "optimizer.safetensors", safetensors([
        ("step", "F32", [], f32(7)), ("w.exp_avg", "F32", [2, 2], f32(0, 0, 0, 0)), ("w.exp_avg_sq", "F32", [2, 2], f32(0, 0, 0, 0))]))
    layout(t, folder + "rng.safetensors", safetensors([("cpu", "U8", [16], bytes(range(16)))]))
    layout(t, folder + "config.yaml", "model: {name: tiny}\ntrain: {steps: 100}\n")
    seed(t, "trainer_state.json", trainer_state())
    seed(t, "trainer_state_zero1.json", trainer_state(world_size=2, zero1=True, optimizer_shards=2))
    seed(t, "trainer_state_other_step.json", trainer_state(step=8, elapsed_seconds=0))


# ---- Waymo TFRecord + protobuf -------------------------------------------------------------------------

def _crc32c_table():
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


CRC32C = _crc32c_table()


def crc32c(data):
    c = 0xFFFFFFFF
    for b in data:
        c = CRC32C[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


assert crc32c(b"123456789") == 0xE3069283


def masked_crc32c(data):
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def tfrecord(payload):
    length = struct.pack("<Q", len(payload))
    return length + struct.pack("<I", masked_crc32c(length)) + payload + struct.pack("<I", masked_crc32c(payload))


class Pb:
    def __init__(self):
        self.s = bytearray()

    def varint(self, v):
        while True:
            b, v = v & 0x7F, v >> 7
            self.s.append(b | (0x80 if v else 0))
            if not v:
                return self

    def tag(self, field, wire):
        return self.varint(field << 3 | wire)

    def u(self, field, v):
        return self.tag(field, 0).varint(v)

    def d(self, field, v):
        self.tag(field, 1).s += struct.pack("<d", v)
        return self

    def f(self, field, v):
        self.tag(field, 5).s += struct.pack("<f", v)
        return self

    def bytes(self, field, b):
        self.tag(field, 2).varint(len(b)).s += b
        return self

    def msg(self, field, m):
        return self.bytes(field, bytes(m.s))

    def doubles(self, field, values, packed):
        if packed:
            return self.bytes(field, struct.pack("<%dd" % len(values), *values))
        for v in values:
            self.d(field, v)
        return self


def transform(m, packed=False):
    return Pb().doubles(1, flat(m), packed)


def matrix_float(shape, values, packed=True):
    m = Pb()
    if packed:
        m.bytes(1, struct.pack("<%df" % len(values), *values))
        dims = Pb().bytes(1, bytes(b for d in shape for b in Pb().varint(d).s))
    else:
        for v in values:
            m.f(1, v)
        dims = Pb()
        for d in shape:
            dims.u(1, d)
    return bytes(m.msg(2, dims).s)


def waymo_frame(k, image, lidar=True):
    frame_pose = rigid(rot_z(math.pi / 6), [100.0 + k, 200.0, 5.0])
    context = Pb().bytes(1, b"synthetic_segment_0001")
    for cam, distortion, extrinsic in ((1, [0.0] * 5, rigid(rot_z(0.0), [1.5, 0.0, 2.0])),
                                       (2, [-0.02, 0.001, 0.0, 0.0, 0.0], rigid(rot_z(math.pi / 4), [1.5, 0.5, 2.0]))):
        cc = Pb().u(1, cam).doubles(2, [5.0, 5.0, 4.0, 3.0] + distortion, packed=cam == 2)
        cc.msg(3, transform(extrinsic, packed=cam == 1)).u(4, 8).u(5, 6).u(6, 2)
        context.msg(2, cc)
    context.msg(3, Pb().u(1, 1).doubles(2, [-0.05, 0.02], False).msg(5, transform(rigid(rot_z(0.0), [0.0, 0.0, 2.0]))))
    context.msg(3, Pb().u(1, 2).d(3, -0.5).d(4, 0.2).msg(5, transform(rigid(rot_z(0.1), [4.0, 0.0, 0.5]))))
    context.msg(4, Pb().bytes(2, b"Day"))  # stats: skipped by the reader
    frame = Pb().msg(1, context).u(2, 1000000000000000 + 100000 * k).msg(3, transform(frame_pose))
    for cam in (1, 2):
        frame.msg(4, Pb().u(1, cam).bytes(2, image).msg(3, transform(frame_pose)).d(5, 1e9 + 0.1 * k).u(99, 7))
    if lidar:
        first, second = [0.0] * 64, [0.0] * 64
        first[(0 * 8 + 3) * 4] = 20.0
        first[(1 * 8 + 6) * 4] = -1.0  # no return
        second[(0 * 8 + 3) * 4] = 10.0
        pose = []
        for _ in range(16):
            pose += [0.0, 0.0, math.pi / 6, 100.0 + k, 200.0, 5.0]
        top = Pb().u(1, 1)
        top.msg(2, Pb().bytes(2, zlib.compress(matrix_float([2, 8, 4], first))).bytes(4, zlib.compress(matrix_float([2, 8, 6], pose))))
        top.msg(3, Pb().bytes(2, zlib.compress(matrix_float([2, 8, 4], second, packed=False))))
        frame.msg(5, top)
        frame.msg(5, Pb().u(1, 2).msg(2, Pb().bytes(2, zlib.compress(matrix_float([1, 4, 2], [5.0, 0, 6.0, 0, 0, 0, 7.5, 1])))))
    frame.msg(6, Pb().bytes(1, b"a laser label"))  # skipped
    return bytes(frame.s)


def make_waymo():
    image = rgb_png()
    seed("waymo_tfrecord", "segment_3_frames.tfrecord", b"".join(tfrecord(waymo_frame(k, image)) for k in range(3)))
    seed("waymo_tfrecord", "segment_cameras_only.tfrecord", tfrecord(waymo_frame(0, image, lidar=False)))
    t = "waymo_range_image"
    seed(t, "range_2x8x4.pb", matrix_float([2, 8, 4], [float(i % 7) * 3.0 - 1.0 for i in range(64)]))
    seed(t, "pose_2x8x6.pb", matrix_float([2, 8, 6], [0.01 * i for i in range(96)]))
    seed(t, "range_1x3x1_unpacked.pb", matrix_float([1, 3, 1], [5.0, -1.0, 12.5], packed=False))


# ---- DDAD .npy / .npz ------------------------------------------------------------------------------------

def npy(descr, shape, data, version=1, fortran="False"):
    header = "{'descr': '%s', 'fortran_order': %s, 'shape': %s, }" % (descr, fortran, shape)
    prefix = 10 if version == 1 else 12
    header += " " * ((64 - (prefix + len(header) + 1) % 64) % 64) + "\n"
    size = struct.pack("<H", len(header)) if version == 1 else struct.pack("<I", len(header))
    return b"\x93NUMPY" + bytes([version, 0]) + size + header.encode("latin1") + data


def make_npy():
    t = "npy_npz"
    points = npy("<f8", "(3, 4)", f64s([float(i) for i in range(12)]))
    seed(t, "points_f8_v1.npy", points)
    seed(t, "points_f4_v2.npy", npy("<f4", "(2, 3)", f32(*range(6)), version=2))
    seed(t, "empty_v3.npy", npy("<f8", "(0, 3)", b"", version=3))
    seed(t, "points.npz", zip_archive([("data.npy", points)]))
    seed(t, "points_deflated.npz", zip_archive([("data.npy", points), ("other.npy", npy("<f4", "(1,)", f32(1)))], compress=True))


# ---- text formats ------------------------------------------------------------------------------------

def pcd_header(fields, sizes, types_, counts, points, data):
    return ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS %s\nSIZE %s\nTYPE %s\nCOUNT %s\n"
            "WIDTH %d\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA %s\n"
            % (" ".join(fields), " ".join(map(str, sizes)), " ".join(types_), " ".join(map(str, counts)), points, points,
               data)).encode()


def make_pcd():
    t = "pcd"
    seed(t, "ascii.pcd", pcd_header(["x", "y", "z", "intensity"], [4] * 4, ["F"] * 4, [1] * 4, 3, "ascii")
         + b"1 2 3 0.5\n-1.5 0 2e1 1\n0 0 0 0\n")
    rows = b"".join(struct.pack("<fffBhd2f", 1.0 * i, 2.0, 3.0 + i, i, -i, 0.25 * i, 0.0, 1.0) for i in range(3))
    seed(t, "binary_mixed.pcd", pcd_header(["x", "y", "z", "ring", "t", "time", "normal"], [4, 4, 4, 1, 2, 8, 4],
                                           ["F", "F", "F", "U", "I", "F", "F"], [1, 1, 1, 1, 1, 1, 2], 3, "binary") + rows)
    seed(t, "binary_nuplan.pcd", pcd_header(["x", "y", "z", "intensity", "ring", "lidar_info"], [4] * 6, ["F"] * 6,
                                            [1] * 6, 2, "binary") + f32(*range(12)) + b"trailing bytes are ignored")


def ply(points):
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n" % len(points))
    return header.encode() + b"".join(struct.pack("<fffBBB", *p) for p in points)


def make_geometry_files():
    seed("ply", "two_points.ply", ply([(0.5, 1.5, 2.5, 255, 0, 10), (-1.0, 0.0, 3.0, 12, 34, 56)]))
    seed("ply", "empty.ply", ply([]))
    seed("tum", "trajectory.txt", "# timestamp tx ty tz qx qy qz qw (world_from_cam)\n0 0 0 0 0 0 0 1\n"
                                  "0.5 1.25 0 -0.5 0 0 0.38268343236508978 0.92387953251128674\n1e9 1 2 3 0.5 0.5 0.5 0.5\n")
    cameras = ("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
               "1 PINHOLE 640 480 500 500 320 240\n2 PINHOLE 8 6 5 5.5 4 3\n")
    images = ("# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
              "1 1 0 0 0 0 0 0 1 frame0.png\n\n2 0.92387953251128674 0 0.38268343236508978 0 1.5 0 0.2 2 frame1.png\n"
              "10 20 -1\n")
    points = ("# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n"
              "1 0.5 1.5 2.5 255 0 10 0\n2 -1 0 3 12 34 56 0.5 1 0 2 1\n")
    for name, text in (("cameras.txt", cameras), ("images.txt", images), ("points3D.txt", points)):
        layout("colmap", name, text)
        seed("colmap", name, text)


def kitti_calib_files():
    def numbers(values):
        return " ".join("%.9e" % v for v in values)

    r = rot_y(0.01)
    cam = ("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n"
           "S_00: 1.392000e+03 5.120000e+02\nR_rect_00: %s\n"
           "P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 "
           "0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00\n"
           "S_rect_02: 1.242000e+03 3.750000e+02\n"
           "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 "
           "2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n"
           "S_rect_03: 1.242000e+03 3.750000e+02\n"
           "P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 "
           "2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03\n" % numbers(flat(r)))
    velo_r = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]
    velo = ("calib_time: 15-Mar-2012 11:37:16\nR: %s\nT: -4.069766e-03 -7.631618e-02 -2.717806e-01\n"
            "delta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n" % numbers(flat(velo_r)))
    imu = "calib_time: 25-May-2012 16:47:16\nR: %s\nT: -8.086759e-01 3.195559e-01 -7.997231e-01\n" % numbers(flat(rot_z(0.002)))
    return {"calib_cam_to_cam.txt": cam, "calib_velo_to_cam.txt": velo, "calib_imu_to_velo.txt": imu}


def make_kitti():
    for name, text in kitti_calib_files().items():
        layout("kitti_calib", name, text)
        seed("kitti_calib", name, text)
    seed("kitti_calib", "calib_crlf.txt", kitti_calib_files()["calib_velo_to_cam.txt"].replace("\n", "\r\n"))
    oxts = ("49.015003823272 8.4342971002335 116.43032836914 0.035752 0.00903 -2.6087069803847 -6.811441479104 "
            "-11.275641809511 13.172716663769 -0.12475264293164 -0.032919903047354 -0.44519814607457 0.042957369847256 "
            "10.209865300506 -0.34030092211055 -0.31686915378551 10.209117821189 0.0090951755733632 -0.023140741253985 "
            "-0.017909034508194 0.0089018002187228 -0.022495299354602 -0.018809330937153 0.027658633371879 "
            "0.012727922061358 4 11 6 6 6\n")
    seed("kitti_oxts", "0000000000.txt", oxts)
    seed("kitti_oxts", "southern.txt", " ".join(["-33.9"] + ["151.2"] + ["0"] * 27 + ["1"]))
    seed("kitti_timestamps", "timestamps.txt", "2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.074347616\n"
                                               "2011-09-26 13:02:26.174598199\n")
    seed("kitti_timestamps", "leap.txt", "2012-02-29 23:59:60.5\r\n\r\n1970-01-01 00:00:00.000000001\r\n")


def make_scene_list():
    seed("scene_list", "split.txt", "# val scenes\nscene-0003\nscene-0012  # trailing comment\n\n\t scene-0013 \n")
    seed("scene_list", "drives.txt", "2011_09_26_drive_0002_sync\n2011_09_26_drive_0005_sync\n")


def make_lidar_bin():
    seed("lidar_bin", "sweep_80_bytes.bin", f32(*[float(i) for i in range(20)]))
    seed("lidar_bin", "sweep_160_bytes.bin", f32(*[0.5 * i for i in range(40)]))


CSV_COLUMNS = ["loss", "depth_conf", "depth_reg", "depth_grad", "lr", "grad_norm", "skipped", "step_seconds",
               "clips_per_second"]


def make_csv():
    t = "metrics_csv"
    header = "step," + ",".join(CSV_COLUMNS) + "\n"

    def row(step, empty=()):
        cells = ["" if c in empty else repr(0.1 * (step + 1) + k) for k, c in enumerate(CSV_COLUMNS)]
        return "%d,%s\n" % (step, ",".join(cells))

    seed(t, "metrics.csv", header + "".join(row(s) for s in range(6)))
    seed(t, "metrics_gaps.csv", header + row(0, empty=("depth_conf", "lr")) + "1," + ",".join(["nan", "inf", "-inf"] + ["1e-300"] * 6)
         + "\n" + row(2))
    seed(t, "metrics_cut_short.csv", header + row(0) + row(1) + row(4) + "5,0.1,0.")
    seed(t, "metrics_crlf.csv", (header + row(0) + row(2) + row(3)).replace("\n", "\r\n"))
    seed(t, "other_columns.csv", "step,loss,lr\n0,1.5,0.001\n1,1.25,0.001\n")


def make_png():
    t = "depth_png"
    seed(t, "depth16.png", depth_png16())
    seed(t, "gray8.png", png(4, 3, 8, 0, [bytes([10 * x + y for x in range(4)]) for y in range(3)]))
    seed(t, "rgb16.png", png(2, 2, 16, 2, [struct.pack(">6H", 0, 1000, 65535, 7, 8, 9)] * 2))
    seed(t, "rgba8.png", png(2, 2, 8, 6, [bytes([255, 0, 0, 128, 0, 255, 0, 255])] * 2))
    seed(t, "gray_alpha16.png", png(2, 1, 16, 4, [struct.pack(">4H", 512, 65535, 0, 0)]))
    seed(t, "palette.png", png(3, 1, 8, 3, [bytes([0, 1, 2])], palette=bytes([255, 0, 0, 0, 255, 0, 0, 0, 255])))


# ---- dictionaries ----------------------------------------------------------------------------------

def dict_entry(text):
    data = text.encode() if isinstance(text, str) else text
    return '"' + "".join(chr(b) if 32 <= b < 127 and b not in (34, 92) else "\\x%02X" % b for b in data) + '"'


def json_words(value, words):
    if isinstance(value, dict):
        for k, v in value.items():
            words.add('"%s"' % k)
            json_words(v, words)
    elif isinstance(value, list):
        for v in value:
            json_words(v, words)
    elif isinstance(value, str) and len(value) <= 24:
        words.add('"%s"' % value)


def write_dict(target, words):
    path = HERE / "dicts" / (target + ".dict")
    lines = ["# libFuzzer dictionary for fuzz_%s, written by fuzz/make_seeds.py" % target]
    lines += [dict_entry(w) for w in sorted(words)]
    write(path, "\n".join(lines) + "\n")


def make_dicts():
    shutil.rmtree(HERE / "dicts", ignore_errors=True)
    for target, files in (("nuscenes_json", list((HERE / "layouts" / "nuscenes_json" / "v1.0-mini").glob("*.json"))),
                          ("ddad_json", list((HERE / "layouts" / "ddad_json").rglob("*.json"))),
                          ("scene_json", [HERE / "layouts" / "scene_json" / "scene.json"]),
                          ("trainer_state_json", [HERE / "corpus" / "trainer_state_json" / "trainer_state.json"])):
        words = {"true", "false", "null", "1e308", "-0", "[]", "{}"}
        for f in files:
            json_words(json.loads(f.read_text()), words)
        write_dict(target, words)
    keys = set()
    for f in list((CHECKOUT / "configs").rglob("*.yaml")) + list((HERE / "corpus" / "config_yaml").glob("*.yaml")):
        keys.update(re.findall(r"([A-Za-z_][A-Za-z0-9_]*):", re.sub(r"#.*", "", f.read_text())))
    write_dict("config_yaml", {k + ": " for k in keys} | {"_base_: ", "&a ", "*a", "!!str ", "{", "[", "~", ".nan", ".inf",
                                                           "- ", "? ", "|\n", ">\n", "'", '"'})
    write_dict("rig_yaml", {"dataset: ", "scene: ", "fps: ", "cameras:", "name: ", "K: ", "ego_from_cam: ", "frames:",
                            "timestamp_us: ", "world_from_ego: ", "CAM_FRONT", "CAM_LEFT", "[", "]", "- ", ".inf"})
    write_dict("pcd", {"VERSION ", "FIELDS ", "SIZE ", "TYPE ", "COUNT ", "WIDTH ", "HEIGHT ", "VIEWPOINT ", "POINTS ",
                       "DATA ", "ascii", "binary", "binary_compressed", " F", " I", " U", " 8", " 4", " 2", " 1", "0.7"})
    write_dict("ply", {"ply\n", "format ", "binary_little_endian", "ascii", "element vertex ", "property ", "float ",
                       "uchar ", "end_header\n"})
    write_dict("colmap", {"PINHOLE", "SIMPLE_PINHOLE", "OPENCV", "# ", "\n\n", " -1"})
    write_dict("kitti_calib", {"calib_time: ", "R_rect_00: ", "P_rect_02: ", "P_rect_03: ", "S_rect_02: ", "S_rect_03: ",
                               "R: ", "T: ", "nan", "inf", "e+308"})
    write_dict("safetensors", {'"dtype"', '"shape"', '"data_offsets"', '"__metadata__"', '"F64"', '"F32"', '"F16"',
                               '"BF16"', '"I64"', '"I32"', '"I16"', '"I8"', '"U8"', '"BOOL"', '"F8_E4M3"', "[0,0]"})


def main():
    shutil.rmtree(HERE / "layouts", ignore_errors=True)
    make_safetensors()
    make_torch_checkpoint()
    make_pickle()
    make_openscene()
    make_config()
    make_rig()
    make_scene_json()
    make_nuscenes()
    make_ddad()
    make_trainer_state()
    make_waymo()
    make_npy()
    make_pcd()
    make_geometry_files()
    make_kitti()
    make_scene_list()
    make_lidar_bin()
    make_csv()
    make_png()
    make_dicts()
    total = sum(p.stat().st_size for d in ("corpus", "layouts", "dicts") for p in (HERE / d).rglob("*") if p.is_file())
    print("fuzz seeds, layouts and dictionaries written under %s (%d bytes)" % (HERE, total))


if __name__ == "__main__":
    main()
