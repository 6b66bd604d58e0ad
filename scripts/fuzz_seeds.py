#!/usr/bin/env python3
"""Writes the seed corpora of the fuzz targets (fuzz/seeds/TARGET/) from the test fixtures and
the generator's output.

Sources: the file contents the tests write through writeText(...) in test/core/*.cpp (raw and
plain string literals), test/data (tokenizer, golden model header), the V2X-Seq-SPD folder that
`synthesize_spd --out DIR --sequences 1 --frames 3` writes (--spd DIR; trimmed: paths renamed
to the stand-in files that fuzz/data_fuzz_entries.h creates, maps cut to a few elements per
section, clouds re-encoded small), and small hand-made PCD and safetensors files in every
encoding and dtype. Deterministic: rerunning gives the same files. Stdlib only.
"""
import argparse
import hashlib
import json
import os
import re
import shutil
import struct
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def write_seed(out, target, data, name=None):
    if isinstance(data, str):
        data = data.encode("utf-8", "surrogateescape")
    folder = os.path.join(out, target)
    os.makedirs(folder, exist_ok=True)
    name = name or hashlib.sha1(data).hexdigest()[:16]
    with open(os.path.join(folder, name), "wb") as f:
        f.write(data)


# ------------------------------------------------------------------ test literals
ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "0": "\0", "\\": "\\", '"': '"', "'": "'"}


def parse_literals(src, pos):
    """Concatenated C++ string literals starting at src[pos:]; returns (text, end) or None."""
    parts = []
    while True:
        m = re.compile(r"\s*").match(src, pos)
        pos = m.end()
        if src.startswith('R"', pos):
            d = re.compile(r'R"([^(]*)\(').match(src, pos)
            end = src.index(")" + d.group(1) + '"', d.end())
            parts.append(src[d.end():end])
            pos = end + len(d.group(1)) + 2
        elif src.startswith('"', pos):
            i = pos + 1
            s = []
            while src[i] != '"':
                if src[i] == "\\":
                    c = src[i + 1]
                    if c == "x":
                        h = re.compile(r"[0-9a-fA-F]+").match(src, i + 2).group(0)
                        s.append(chr(int(h, 16)))
                        i += 2 + len(h)
                        continue
                    s.append(ESCAPES.get(c, c))
                    i += 2
                else:
                    s.append(src[i])
                    i += 1
            parts.append("".join(s))
            pos = i + 1
        else:
            break
    return ("".join(parts), pos) if parts else None


def test_literals():
    """(test file, text) of every writeText(path, LITERAL) in test/core."""
    out = []
    folder = os.path.join(ROOT, "test", "core")
    for name in sorted(os.listdir(folder)):
        if not name.endswith((".cpp", ".h")):
            continue
        src = open(os.path.join(folder, name), encoding="utf-8").read()
        for m in re.finditer(r"writeText\(", src):
            # Skip the path argument up to its top-level comma.
            depth, i = 0, m.end()
            while i < len(src):
                c = src[i]
                if c in "([{":
                    depth += 1
                elif c in ")]}":
                    if depth == 0:
                        break
                    depth -= 1
                elif c == "," and depth == 0:
                    break
                elif c == '"':
                    i = src.index('"', i + 1)
                i += 1
            if i >= len(src) or src[i] != ",":
                continue
            lit = parse_literals(src, i + 1)
            if lit is not None:
                out.append((name, lit[0]))
    return out


# ------------------------------------------------------------------ PCD
def lzf_literal(data):
    """LZF stream of literal runs only (valid for PCL's lzf_decompress)."""
    out = bytearray()
    for i in range(0, len(data), 32):
        chunk = data[i:i + 32]
        out.append(len(chunk) - 1)
        out += chunk
    return bytes(out)


def pcd(fields, sizes, types, counts, points, encoding):
    """PCD text header + body; points is a list of tuples of values (one per field element)."""
    n = len(points)
    head = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS %s\nSIZE %s\nTYPE %s\nCOUNT %s\n"
            "WIDTH %d\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA %s\n" %
            (" ".join(fields), " ".join(map(str, sizes)), " ".join(types), " ".join(map(str, counts)), n, n,
             encoding))
    fmt = {("F", 4): "f", ("F", 8): "d", ("U", 1): "B", ("U", 2): "H", ("U", 4): "I", ("I", 1): "b",
           ("I", 2): "h", ("I", 4): "i"}
    if encoding == "ascii":
        return (head + "".join(" ".join(repr(v) for v in p) + "\n" for p in points)).encode()
    # Element formats in field order, COUNT times each.
    elems = []
    for s, t, c in zip(sizes, types, counts):
        elems += [fmt[(t, s)]] * c
    if encoding == "binary":
        return head.encode() + b"".join(struct.pack("<" + "".join(elems), *p) for p in points)
    # binary_compressed: field by field (all points' values of field 0, then field 1, ...).
    body = bytearray()
    k = 0
    for s, t, c in zip(sizes, types, counts):
        for p in points:
            body += struct.pack("<" + fmt[(t, s)] * c, *p[k:k + c])
        k += c
    comp = lzf_literal(bytes(body))
    return head.encode() + struct.pack("<II", len(comp), len(body)) + comp


def pcd_seeds(out, spd):
    veh = [(1.5, -2.0, 0.25, 17, 1626155123.8), (float("nan"), 0.0, 0.0, 3, 1626155123.81),
           (10.0, 20.0, -1.0, 255, 1626155123.9)]
    inf = [(1.0, 2.0, 3.0, 0.5), (-4.0, 5.5, 0.0, 1.0)]
    for enc in ("ascii", "binary", "binary_compressed"):
        write_seed(out, "data_pcd", pcd(["x", "y", "z", "intensity", "timestamp"], [4, 4, 4, 1, 8],
                                        ["F", "F", "F", "U", "F"], [1] * 5, veh, enc), "vehicle_" + enc)
        write_seed(out, "data_pcd", pcd(["x", "y", "z", "intensity"], [4] * 4, ["F"] * 4, [1] * 4, inf, enc),
                   "infra_" + enc)
        # Odd layouts: doubles and a uint16 ring; integer coordinates; a COUNT 3 field; no intensity.
        write_seed(out, "data_pcd", pcd(["x", "y", "z", "ring"], [8, 8, 8, 2], ["F", "F", "F", "U"], [1] * 4,
                                        [(1.0, 2.0, 3.0, 7), (4.0, 5.0, 6.0, 8)], enc), "ring_" + enc)
        write_seed(out, "data_pcd", pcd(["x", "y", "z", "intensity"], [2, 2, 1, 4], ["I", "U", "I", "U"],
                                        [1] * 4, [(-3, 4, -5, 9), (300, 2, 1, 0)], enc), "ints_" + enc)
        write_seed(out, "data_pcd", pcd(["normal", "x", "y", "z"], [4, 4, 4, 4], ["F"] * 4, [3, 1, 1, 1],
                                        [(0.0, 0.0, 1.0, 1.0, 2.0, 3.0)], enc), "count3_" + enc)
        write_seed(out, "data_pcd", pcd(["x", "y", "z"], [4] * 3, ["F"] * 3, [1] * 3, [], enc), "empty_" + enc)
    if spd:
        # The generator's header with the start of its (cut) body: header words of a real file.
        for side in ("vehicle-side", "infrastructure-side"):
            data = open(os.path.join(spd, side, "velodyne", "000000.pcd"), "rb").read()
            write_seed(out, "data_pcd", data[:data.index(b"DATA") + 64], "generator_cut_" + side)


# ------------------------------------------------------------------ JSON readers
def trim_map(m, keep=3):
    return {k: dict(list(v.items())[:keep]) if isinstance(v, dict) else v for k, v in m.items()}


def spd_seeds(out, spd):
    info = {}
    for side in ("vehicle-side", "infrastructure-side", "cooperative"):
        info[side] = json.load(open(os.path.join(spd, side, "data_info.json")))
    # Paths -> the stand-in file "p" that fuzzSpdInfo creates on each side (empty stays empty).
    for side in ("vehicle-side", "infrastructure-side"):
        for r in info[side]:
            for k in r:
                if k.endswith("_path") and r[k]:
                    r[k] = "p"
    split = open(os.path.join(spd, "cooperative-split-data-spd.json")).read()
    parts = [json.dumps(info[s], separators=(",", ":")) for s in ("vehicle-side", "infrastructure-side",
                                                                 "cooperative")]
    write_seed(out, "data_spd_info", "\0".join(parts + [split]), "generator_with_split")
    write_seed(out, "data_spd_info", "\0".join(parts), "generator")
    # String-typed numbers and timestamps in seconds, an empty offset, an infra sequence override.
    v = [dict(info["vehicle-side"][0], pointcloud_timestamp="1626155123.8", num_frames="3")]
    c = [dict(info["cooperative"][0], system_error_offset="", infrastructure_sequence="")]
    write_seed(out, "data_spd_info", "\0".join([json.dumps(v), json.dumps(info["infrastructure-side"][:1]),
                                                json.dumps(c)]), "string_numbers")

    for sub, target in (("vehicle-side/calib/lidar_to_novatel", "data_calib"),
                        ("vehicle-side/calib/novatel_to_world", "data_calib"),
                        ("infrastructure-side/calib/virtuallidar_to_world", "data_calib"),
                        ("vehicle-side/label/lidar", "data_labels"),
                        ("infrastructure-side/label/virtuallidar", "data_labels"),
                        ("cooperative/label", "data_labels")):
        data = open(os.path.join(spd, sub, "000000.json"), "rb").read()
        if target == "data_labels":
            data = json.dumps(json.loads(data)[:3]).encode()  # a few boxes are enough
        write_seed(out, target, data, "generator_" + sub.replace("/", "_"))
    for name in os.listdir(os.path.join(spd, "maps")):
        m = json.load(open(os.path.join(spd, "maps", name)))
        write_seed(out, "data_hd_map", json.dumps(trim_map(m)), "generator_map")


def dair_seeds(out):
    rec = {"infrastructure_image_path": "infrastructure-side/image/p.jpg",
           "infrastructure_pointcloud_path": "p.pcd", "vehicle_image_path": "vehicle-side/image/p.jpg",
           "vehicle_pointcloud_path": "p.pcd", "cooperative_label_path": "l.json",
           "system_error_offset": {"delta_x": "0.3", "delta_y": -0.2}}
    write_seed(out, "data_dair_v2x_c_info", json.dumps([rec]), "one_record")
    write_seed(out, "data_dair_v2x_c_info", json.dumps([dict(rec, system_error_offset=""),
                                                        dict(rec, vehicle_pointcloud_path="q.pcd")]),
               "empty_offset_and_missing")


def classify(text):
    """Fuzz targets whose reader a test literal was written for."""
    t = text.lstrip()
    if t.startswith(("# .PCD", "VERSION", "FIELDS")) or "\nDATA " in text or "FIELDS" in text:
        return ["data_pcd"]
    targets = []
    if any(k in text for k in ("rotation", "cam_K", '"P"', "translation")):
        targets.append("data_calib")
    if "3d_dimensions" in text or '"type"' in text:
        targets.append("data_labels")
    if any(k in text for k in ("LANE", "JUNCTION", "CROSSWALK", "STOPLINE")):
        targets.append("data_hd_map")
    if "_pointcloud_path" in text:
        targets.append("data_dair_v2x_c_info")
    if "frame_id" in text or "vehicle_frame" in text or "cooperative_split" in text:
        targets.append("data_spd_info")
    if "merges" in text or "added_tokens" in text:
        targets.append("text_tokenizer_json")
    # Short malformed JSON fits every JSON reader.
    return targets or ["data_calib", "data_labels", "data_hd_map"]


# ------------------------------------------------------------------ tokenizer and safetensors
def text_seeds(out):
    tok_path = os.path.join(ROOT, "test", "data", "tokenizer", "tokenizer.json")
    tok = json.load(open(tok_path))
    write_seed(out, "text_tokenizer_json", open(tok_path, "rb").read(), "test_tokenizer")
    # The same with few merges and no normalizer, and with merges written as pairs.
    small = dict(tok, normalizer=None)
    small["model"] = dict(tok["model"], merges=tok["model"]["merges"][:20])
    write_seed(out, "text_tokenizer_json", json.dumps(small), "few_merges_no_nfc")
    pairs = dict(tok)
    pairs["model"] = dict(tok["model"], merges=[m.split(" ", 1) if isinstance(m, str) else m
                                                for m in tok["model"]["merges"][:20]])
    write_seed(out, "text_tokenizer_json", json.dumps(pairs), "merge_pairs")

    corpus = open(os.path.join(ROOT, "test", "data", "tokenizer", "corpus.txt"), "rb").read().split(b"\n")
    for i in range(0, min(len(corpus), 80), 10):
        write_seed(out, "text_tokenizer_encode", bytes([i // 10 % 8]) + b"\n".join(corpus[i:i + 10]),
                   "corpus_%02d" % (i // 10))
    golden = json.load(open(os.path.join(ROOT, "test", "data", "tokenizer", "golden.json")))
    cases = golden if isinstance(golden, list) else golden.get("cases", [])
    for k, case in enumerate(cases[:24]):
        text = case.get("text") if isinstance(case, dict) else None
        if isinstance(text, str):
            write_seed(out, "text_tokenizer_encode", bytes([k % 8]) + text.encode("utf-8", "surrogatepass"),
                       "golden_%02d" % k)
    write_seed(out, "text_tokenizer_encode", b"\x03<|im_start|>user\nhi<|im_end|>\n\xff\xc3(", "specials")
    write_seed(out, "text_tokenizer_encode", b"\x02" + struct.pack("<6i", 0, 1, 255, 508, 511, -1), "ids")


def safetensors(entries, metadata=None, pad=True):
    header = {}
    if metadata is not None:
        header["__metadata__"] = metadata
    data = bytearray()
    size = {"F32": 4, "F16": 2, "BF16": 2}
    for name, dtype, shape in entries:
        n = size[dtype]
        for d in shape:
            n *= d
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [len(data), len(data) + n]}
        data += bytes((i * 7) & 0xFF for i in range(n))
    h = json.dumps(header, separators=(",", ":")).encode()
    if pad:
        h += b" " * ((8 - (len(h) + 8) % 8) % 8)
    return struct.pack("<Q", len(h)) + h + bytes(data)


def nn_seeds(out):
    write_seed(out, "nn_safetensors", safetensors([("a", "F32", [2, 3]), ("b", "F16", [4]), ("c", "BF16", [1, 1, 2]),
                                                   ("s", "F32", []), ("z", "F32", [0, 5])], {"format": "pt"}),
               "all_dtypes")
    write_seed(out, "nn_safetensors", safetensors([("w", "F32", [3])], pad=False), "unpadded")
    golden = open(os.path.join(ROOT, "test", "data", "golden", "qwen2-tiny", "model.safetensors"), "rb").read()
    n = struct.unpack("<Q", golden[:8])[0]
    # The tiny model's real header (its data cut off: every range then lies outside the file).
    write_seed(out, "nn_safetensors", golden[:8 + n + 64], "qwen2_tiny_header")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "fuzz", "seeds"))
    ap.add_argument("--spd", help="folder written by synthesize_spd --sequences 1 --frames 3")
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    for name, text in test_literals():
        for target in classify(text):
            write_seed(args.out, target, text, "test_" + name.split(".")[0] + "_" +
                       hashlib.sha1(text.encode("utf-8", "surrogateescape")).hexdigest()[:8])
    pcd_seeds(args.out, args.spd)
    if args.spd:
        spd_seeds(args.out, args.spd)
    else:
        print("fuzz_seeds: no --spd folder: generator seeds left out", file=sys.stderr)
    dair_seeds(args.out)
    text_seeds(args.out)
    nn_seeds(args.out)
    for target in sorted(os.listdir(args.out)):
        files = os.listdir(os.path.join(args.out, target))
        size = sum(os.path.getsize(os.path.join(args.out, target, f)) for f in files)
        print("fuzz_seeds: %-22s %3d files %7d bytes" % (target, len(files), size))


if __name__ == "__main__":
    main()
