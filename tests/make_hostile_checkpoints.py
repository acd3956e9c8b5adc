#!/usr/bin/python3
"""Write small checkpoints that would make an unbounded reader use gigabytes.

    make_hostile_checkpoints.py OUTDIR

Regression inputs for the readers' memory budgets (tests/test_cli.cpp,
HostileCheckpointsStayInTheirMemoryBudget). Each pickle re-uses memoised
values so that a few bytes of opcodes materialise much more memory:

  memo_sets.pth         a memoised list of 60,000 Nones turned into 3,000 sets
                        (each set copies the list: ~1.4 GB unbounded)
  memo_dict_keys.pth    3,000 dicts keyed by one memoised 500 KB string (the
                        dict index copies the key: ~1.5 GB)
  memo_persid.pth       3,000 BINPERSID of one memoised persistent id with a
                        500 KB storage key (each storage copies its key)
  zip_unviewed.pth      a zip checkpoint whose 4-element tensor views a
                        deflated 1 GiB storage of zeros (~1 MB on disk)
  zip_over_budget.pth   a zip checkpoint whose one tensor views all of a
                        deflated 320 MiB storage (more than the storage budget
                        for a file of its size)

Standard library only; the legacy ones are torch.save's legacy layout up to
the object pickle, which is where the reader stops.
"""

import os
import struct
import sys
import zipfile
import zlib

LEGACY_HEADER = (
    b"\x80\x02\x8a\x0a" + bytes([0x6C, 0xFC, 0x9C, 0x46, 0xF9, 0x20, 0x6A, 0xA8, 0x50, 0x19]) + b"."
    + b"\x80\x02M" + struct.pack("<H", 1001) + b"."
    + b"\x80\x02}(X" + struct.pack("<I", 13) + b"little_endian\x88u."
)
REPEATS = 3000


def unicode(text):
    data = text.encode()
    return b"X" + struct.pack("<I", len(data)) + data


def memo_sets():
    body = b"(" + b"N" * 60000 + b"lq\x00"  # the list, memo 0
    body += b"c__builtin__\nset\nq\x01"  # the callable, memo 1
    body += b"0"
    body += b"(" + b"h\x01h\x00\x85R" * REPEATS + b"l"
    return body


def memo_dict_keys():
    body = unicode("k" * 500000) + b"q\x00" + b"0"
    body += b"(" + b"}h\x00Ns" * REPEATS + b"l"
    return body


def memo_persid():
    pid = b"(" + unicode("storage") + b"ctorch\nFloatStorage\n" + unicode("k" * 500000)
    pid += unicode("cpu") + b"J" + struct.pack("<i", 1) + b"Ntq\x00" + b"0"
    return pid + b"(" + b"h\x00Q" * REPEATS + b"l"


def legacy(body):
    return LEGACY_HEADER + b"\x80\x02" + body + b"."


def zip_checkpoint(path, numel_stored, view_numel):
    """One float tensor of `view_numel` elements over a storage of zeros."""
    pid = b"(" + unicode("storage") + b"ctorch\nFloatStorage\n" + unicode("0") + unicode("cpu")
    pid += b"J" + struct.pack("<i", numel_stored) + b"tQ"
    rebuild = b"ctorch._utils\n_rebuild_tensor_v2\n(" + pid + b"J\x00\x00\x00\x00"
    rebuild += b"(J" + struct.pack("<i", view_numel) + b"t(J\x01\x00\x00\x00t"
    rebuild += b"\x89ccollections\nOrderedDict\n)RtR"
    state = b"\x80\x02ccollections\nOrderedDict\n)R" + unicode("w") + rebuild + b"s."
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as archive:
        archive.writestr("archive/data.pkl", state)
        archive.writestr("archive/byteorder", "little")
        info = zipfile.ZipInfo("archive/data/0")
        info.compress_type = zipfile.ZIP_DEFLATED
        with archive.open(info, "w", force_zip64=True) as entry:
            chunk = bytes(1 << 20)
            left = numel_stored * 4
            while left:
                entry.write(chunk[: min(left, len(chunk))])
                left -= min(left, len(chunk))


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    for name, body in (("memo_sets", memo_sets()), ("memo_dict_keys", memo_dict_keys()),
                       ("memo_persid", memo_persid())):
        with open(os.path.join(out, name + ".pth"), "wb") as f:
            f.write(legacy(body))
    zip_checkpoint(os.path.join(out, "zip_unviewed.pth"), (1 << 30) // 4, 4)
    zip_checkpoint(os.path.join(out, "zip_over_budget.pth"), (320 << 20) // 4, (320 << 20) // 4)


if __name__ == "__main__":
    main()
