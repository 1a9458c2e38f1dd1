"""Hypothesis strategies of file corruption, and the pure function that applies them.

A mutation is a tuple ``(op, where, byte, junk)``: ``where`` in [0, 1] picks the offset (or line),
``byte`` a replacement byte / field index, ``junk`` a replacement token. Ops:

- ``flip``      replace one byte;             ``truncate``  cut the file at an offset;
- ``insert``    insert a junk token;          ``drop``/``dup``/``swap``  delete, repeat, exchange lines;
- ``field``     one field of one line -> junk; ``nonfinite``  one numeric field -> nan/inf/1e309;
- ``header``    damage the first line (junk field, dropped or repeated field);
- ``empty``     the empty file;               ``header_only``  keep only the first line.

:func:`apply` is deterministic, so a failing case shrinks and replays.

Two sources draw mutation lists with the same distribution: :func:`mutations`, a hypothesis strategy
(fresh randomness and shrinking, for the long ``-m fuzz`` runs), and :func:`seeded_cases`, a pure
function of a seed string, for the default run, so that its cases do not change with the installed
hypothesis version (whose derandomized draws change between releases).
"""

from __future__ import annotations

import random
import re
from collections.abc import Iterator

from hypothesis import strategies as st

OPS = ("flip", "truncate", "insert", "drop", "dup", "swap", "field", "nonfinite", "header", "empty", "header_only")
JUNK = (b"", b"x", b"nan", b"NaN", b"inf", b"-inf", b"1e309", b"-1e309", b"1,2", b'"', b"\x00", b"\xff\xfe", b"  ",
        b"\t", b"-", b"9" * 40, b"1e5", b"-0", b"\r", b"\n", b"\xef\xbb\xbf", b"PAR1", b"\x89MCAP0\r\n", b"{", b"]",
        b"null", b"true", b'"format_version": 99', b"-1", b"0", b"1e-320")
NONFINITE = (b"nan", b"inf", b"-inf", b"1e309", b"-1e309", b"NaN", b"Infinity")
_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")

Mutation = tuple[str, float, int, bytes]


def mutation(ops: tuple[str, ...] = OPS) -> st.SearchStrategy[Mutation]:
    return st.tuples(st.sampled_from(ops), st.floats(0, 1), st.integers(0, 255), st.sampled_from(JUNK))


def mutations(ops: tuple[str, ...] = OPS, max_size: int = 3) -> st.SearchStrategy[list[Mutation]]:
    """1..max_size mutations, applied in order."""
    return st.lists(mutation(ops), min_size=1, max_size=max_size)


#: Offsets that hypothesis's float strategy favours and a uniform draw almost never hits: the file's
#: first and last bytes, where headers, magic numbers and footers live.
EDGE_WHERE = (0.0, 1e-9, 0.001, 0.01, 0.5, 0.99, 0.999, 1.0 - 1e-9, 1.0)


def draw(rng: random.Random, ops: tuple[str, ...] = OPS, max_size: int = 3) -> list[Mutation]:
    """1..max_size mutations drawn from ``rng`` (the distribution of :func:`mutations`)."""
    def where() -> float:
        return rng.choice(EDGE_WHERE) if rng.random() < 0.2 else rng.random()

    return [(rng.choice(ops), where(), rng.randrange(256), rng.choice(JUNK)) for _ in range(rng.randint(1, max_size))]


def seeded_cases(seed: str, n: int, ops: tuple[str, ...] = OPS, max_size: int = 3) -> Iterator[list[Mutation]]:
    """``n`` mutation lists, the same for the same ``seed`` on every machine and library version."""
    rng = random.Random(seed)  # str seeds hash with SHA-512: stable across Python runs and versions
    for _ in range(n):
        yield draw(rng, ops, max_size)


def edge_bit_flips(data: bytes, edge: int = 768, mask: int = 0x01) -> Iterator[tuple[int, bytes]]:
    """``(offset, data with one bit flipped)`` for every byte in the first and last ``edge`` bytes.

    Containers keep their structure at the ends (magic, superblock and header first; zip central
    directory, parquet footer, MCAP summary last), and one flipped flag bit there is what a random
    draw rarely hits: the encrypted-member bit of an NPZ's central directory escaped seeded draws.
    """
    n = len(data)
    for i in sorted(set(range(min(edge, n))) | set(range(max(0, n - edge), n))):
        yield i, data[:i] + bytes([data[i] ^ mask]) + data[i + 1:]


#: For binary containers (npz, parquet, mcap, msgpack): line ops make little sense, bytes do.
BINARY_OPS = ("flip", "flip", "flip", "truncate", "insert", "drop", "swap", "empty")
#: For JSON documents: text edits plus number damage.
TEXT_OPS = OPS


def _split_sep(line: bytes) -> bytes:
    for sep in (b",", b"\t", b" "):
        if sep in line:
            return sep
    return b","


def apply(data: bytes, muts: list[Mutation]) -> bytes:
    """``data`` with every mutation applied in turn."""
    for op, where, byte, junk in muts:
        if op == "empty":
            data = b""
        if not data:
            return data
        i = min(int(where * len(data)), len(data) - 1)
        if op == "flip":
            data = data[:i] + bytes([byte if byte != data[i] else byte ^ 0xFF]) + data[i + 1:]
        elif op == "truncate":
            data = data[:i]
        elif op == "insert":
            data = data[:i] + junk + data[i:]
        elif op == "nonfinite":
            numbers = list(_NUMBER.finditer(data))
            if numbers:
                m = numbers[min(int(where * len(numbers)), len(numbers) - 1)]
                data = data[:m.start()] + NONFINITE[byte % len(NONFINITE)] + data[m.end():]
        else:
            lines = data.split(b"\n")
            k = min(int(where * len(lines)), len(lines) - 1)
            if op == "drop":
                del lines[k]
            elif op == "dup":
                lines.insert(k, lines[k])
            elif op == "swap":
                j = (k + 1 + byte) % len(lines)
                lines[k], lines[j] = lines[j], lines[k]
            elif op == "header_only":
                lines = lines[:1] + [b""]
            elif op in ("field", "header"):
                k = 0 if op == "header" else k
                sep = _split_sep(lines[k])
                fields = lines[k].split(sep)
                f = byte % len(fields)
                if op == "header" and byte % 3 == 1:
                    del fields[f]
                elif op == "header" and byte % 3 == 2:
                    fields.insert(f, fields[f])
                else:
                    fields[f] = junk
                lines[k] = sep.join(fields)
            data = b"\n".join(lines)
    return data
