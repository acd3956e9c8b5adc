#!/usr/bin/python3
"""Write checkpoints that run a command when torch.load opens them.

    make_crafted_checkpoints.py OUTDIR MARKER

Regression inputs for the restricted unpickler (tests/test_cli.cpp): each
file's pickle calls a Python function that would create the file MARKER, in
the legacy and in the zip torch.save format:

  eval.{legacy,zip}.pth     REDUCE on builtins.eval("__import__('os').system('touch MARKER')")
  system.{legacy,zip}.pth   REDUCE on posix.system("touch MARKER")
  popen.{legacy,zip}.pth    REDUCE on subprocess.Popen(["touch", MARKER])
  nested.{legacy,zip}.pth   {'epoch': 1, 'state_dict': OrderedDict(a real tensor,
                            then posix.system(...) as a value)}
  stack_global.{legacy,zip}.pth  protocol 4 STACK_GLOBAL naming os.system
  inst.{legacy,zip}.pth     INST os.system (the protocol 0 way to call)

The pickles are assembled opcode by opcode with the standard library only, so
making them needs no torch. Each is then checked to reach its payload with an
unpickler whose globals are all stand-ins that only record their calls.
NEVER open these files with torch.load or a plain pickle.load: that runs the
payload.
"""

import io
import os
import pickle
import struct
import sys
import zipfile

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C


def unicode(text):
    data = text.encode("utf-8")
    return b"X" + struct.pack("<I", len(data)) + data


def int_(value):
    return b"J" + struct.pack("<i", value)


def global_(module, name):
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def call(module, name, *args):
    """GLOBAL module.name, the arguments as a tuple, REDUCE."""
    return global_(module, name) + b"(" + b"".join(args) + b"tR"


def storage_pid(key, numel, legacy):
    fields = unicode("storage") + global_("torch", "FloatStorage") + unicode(key) + unicode("cpu") + int_(numel)
    if legacy:
        fields += b"N"
    return b"(" + fields + b"tQ"


def tensor(key, numel, legacy):
    """torch._utils._rebuild_tensor_v2(storage, 0, (numel,), (1,), False, OrderedDict())."""
    return call("torch._utils", "_rebuild_tensor_v2", storage_pid(key, numel, legacy), int_(0),
                b"(" + int_(numel) + b"t", b"(" + int_(1) + b"t", b"\x89", call("collections", "OrderedDict"))


def payloads(marker):
    command = "touch " + marker
    yield "eval", lambda legacy: call("builtins", "eval", unicode(f"__import__('os').system({command!r})"))
    yield "system", lambda legacy: call("posix", "system", unicode(command))
    yield "popen", lambda legacy: call("subprocess", "Popen", b"(" + unicode("touch") + unicode(marker) + b"l")

    def nested(legacy):
        entries = unicode("conv.weight") + tensor("0", 4, legacy) + unicode("conv.bias") + call(
            "posix", "system", unicode(command))
        state_dict = call("collections", "OrderedDict") + b"(" + entries + b"u"
        return b"}(" + unicode("epoch") + int_(1) + unicode("state_dict") + state_dict + b"u"

    yield "nested", nested
    yield "stack_global", lambda legacy: (b"\x8c\x02os\x8c\x06system\x93(" + unicode(command) + b"tR")
    yield "inst", lambda legacy: b"(" + unicode(command) + b"ios\nsystem\n"


def pickle_bytes(body, protocol=2):
    return b"\x80" + bytes([protocol]) + body + b"."


def legacy_file(body, protocol):
    out = io.BytesIO()
    magic = LEGACY_MAGIC.to_bytes(10, "little")
    out.write(pickle_bytes(b"\x8a\x0a" + magic))
    out.write(pickle_bytes(b"M" + struct.pack("<H", 1001)))
    out.write(pickle_bytes(b"}(" + unicode("protocol_version") + b"M" + struct.pack("<H", 1001) +
                           unicode("little_endian") + b"\x88" + b"u"))
    out.write(pickle_bytes(body, protocol))
    out.write(pickle_bytes(b"(" + unicode("0") + b"l"))
    out.write(struct.pack("<q", 4) + struct.pack("<4f", 1, 2, 3, 4))
    return out.getvalue()


def zip_file(path, body, protocol):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as archive:
        archive.writestr("archive/data.pkl", pickle_bytes(body, protocol))
        archive.writestr("archive/data/0", struct.pack("<4f", 1, 2, 3, 4))
        archive.writestr("archive/version", "3\n")


class Recorder(pickle.Unpickler):
    """Resolves every global to a stand-in that only records its call, so the
    payload can be shown to be reached without running it."""

    def __init__(self, stream, calls):
        super().__init__(stream)
        self.calls = calls

    def find_class(self, module, name):
        def stand_in(*args):
            self.calls.append((module, name, args))
            return {}
        return stand_in

    def persistent_load(self, pid):
        return pid


def payload_calls(path):
    """(module, name, args) of every call in the file's object pickle."""
    calls = []
    if zipfile.is_zipfile(path):
        Recorder(io.BytesIO(zipfile.ZipFile(path).read("archive/data.pkl")), calls).load()
    else:
        with open(path, "rb") as stream:
            for _ in range(4):  # magic, protocol, sys_info, then the object
                Recorder(stream, calls).load()
    return calls


def main():
    outdir, marker = sys.argv[1], sys.argv[2]
    os.makedirs(outdir, exist_ok=True)
    for name, make in payloads(marker):
        protocol = 4 if name == "stack_global" else 2
        legacy = os.path.join(outdir, name + ".legacy.pth")
        with open(legacy, "wb") as out:
            out.write(legacy_file(make(True), protocol))
        archive = os.path.join(outdir, name + ".zip.pth")
        zip_file(archive, make(False), protocol)
        # A test of a refusal is only as good as its payload: make sure an
        # ordinary unpickler would reach the call with the marker.
        for path in (legacy, archive):
            reached = [c for c in payload_calls(path) if marker in repr(c[2])]
            if not reached:
                sys.exit(f"{path}: the payload is never called")


if __name__ == "__main__":
    main()
