"""Scratch storage that stages share: a pool the stages borrow temporaries from at assembly.

Most of a stage's own arrays are *temporaries of one step*: solver vectors, a sweep's
ping-pong buffer, a multigrid hierarchy rebuilt at every solve. Each stage holding its own
set makes the memory the sum over the stages; since the stages of a substep run one after
another, they can share the bytes instead, and the memory becomes the largest stage's set.

The contract (``state.scratch``, a :class:`ScratchPool`, one per state):

- **Borrow at assembly.** In ``setup(state)`` a stage calls
  ``state.scratch.borrow(self, shape, dtype, name)`` for each temporary and keeps the Warp
  array it gets (a view into the pool: use it like any array, in structs, flattened...).
  The pool is sealed when the pipeline is assembled; a later borrow (from ``step()``, which
  must not allocate anyway) raises :class:`ScratchMisuse`.
- **Live only during the borrower's step.** At the start of each ``step()`` the contents are
  undefined (another stage's step has written the same bytes since), and after the step
  they may be overwritten. Write before you read, within one step. Whatever must survive
  from one substep to the next (warm starts, RNG counters, accounts, flags read by
  ``check`` or ``diagnostics`` between steps) stays in the stage's own arrays or in declared
  fields.
- **One borrower's arrays never overlap one another**; two borrowers' arrays may share
  bytes. Each borrower lays its arrays out from the start of the pool, first fit over the
  pool's chunks (after its own arrays in each, 256-byte aligned), adding a chunk of the
  array's size only where none has room, so the pool holds about the largest borrower's
  total, not the sum. Borrowing the large arrays first packs best (small ones fill the gaps).
- **Not checkpointed.** ``glaze_core.statedict.owned_arrays`` leaves pool arrays out of a
  stage's ``state_dict``: by the contract they carry nothing across steps, so a stage that
  relied on them would resume differently (what ``tests/test_checkpoint.py`` compares).
- **Misuse is caught where it can be:** a borrow after assembly raises; with
  ``simulation.poison_scratch = true`` (a debugging switch, one fill per stage per substep)
  the scheduler fills every borrower's bytes with NaN (all bits set) right after its step,
  so a stage that reads scratch it did not write in the same step computes NaN, which the
  between-step finite check reports naming the stage.

Only the stage that borrowed an array may launch on it, and only inside its own ``step()``;
``diagnostics``/``check`` must not read it (another stage may have overwritten it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import warp as wp

ALIGN = 256
"""Byte alignment of every borrowed array (a whole number of CUDA memory transactions)."""


class ScratchMisuse(RuntimeError):
    """A stage broke the scratch contract (borrowed after assembly, or asked for a bad shape)."""


def _holder_name(holder: Any) -> str:
    return getattr(holder, "key", None) or (holder if isinstance(holder, str) else type(holder).__name__)


@dataclass
class Loan:
    """One borrowed array: who holds it, its name, where it lies (chunk, byte offset, bytes) and the view."""

    holder: str
    name: str
    chunk: int
    offset: int
    nbytes: int
    array: wp.array


@dataclass
class _Borrower:
    ends: dict[int, int] = field(default_factory=dict)  # chunk -> end of the holder's last loan in it [B]
    loans: list[Loan] = field(default_factory=list)
    poison_views: list[wp.array] = field(default_factory=list)


class ScratchPool:
    """Byte chunks on one device that stages borrow views from (see the module docstring for the contract)."""

    def __init__(self, device):
        self.device = device
        self.chunks: list[wp.array] = []  # uint8 arrays
        self._borrowers: dict[int, _Borrower] = {}
        self._names: dict[int, str] = {}
        self.sealed = False

    # ------------------------------------------------------------------ lending
    def borrow(self, holder: Any, shape, dtype, name: str = "") -> wp.array:
        """An array of ``shape`` and ``dtype`` from the pool, for ``holder`` (a stage; ``name`` for messages).

        Its contents are undefined at the start of each of the holder's steps and its own only inside them (see
        the module docstring)."""
        who = _holder_name(holder)
        if self.sealed:
            raise ScratchMisuse(f"{who} borrowed scratch {name!r} after the pipeline was assembled: scratch is lent "
                                "in setup() only (step() must not allocate)")
        shape = (int(shape),) if isinstance(shape, int) else tuple(int(s) for s in shape)
        if not shape or any(s < 0 for s in shape):
            raise ScratchMisuse(f"{who}: scratch {name!r} has an invalid shape {shape}")
        nbytes = max(1, math.prod(shape)) * wp.types.type_size_in_bytes(dtype)
        b = self._borrowers.setdefault(id(holder), _Borrower())
        self._names[id(holder)] = who
        # first fit: the first chunk with room after the holder's own loans in it, else a new chunk
        ci = next((i for i, c in enumerate(self.chunks) if _aligned(b.ends.get(i, 0)) + nbytes <= c.shape[0]), None)
        if ci is None:
            ci = len(self.chunks)
            self.chunks.append(wp.zeros(_aligned(nbytes), dtype=wp.uint8, device=self.device))
        off = _aligned(b.ends.get(ci, 0))
        chunk = self.chunks[ci]
        view = wp.array(ptr=chunk.ptr + off, dtype=dtype, shape=shape, capacity=nbytes, device=self.device)
        view._ref = chunk  # keep the chunk alive as long as the view
        b.ends[ci] = off + nbytes
        b.loans.append(Loan(who, name, ci, off, nbytes, view))
        return view

    def seal(self) -> None:
        """End of assembly: no more borrowing; the poison views of every borrower are made."""
        self.sealed = True
        for b in self._borrowers.values():
            b.poison_views = [self._word_view(ln) for ln in b.loans]

    # ------------------------------------------------------------------ checks and accounting
    def poison(self, holder: Any) -> None:
        """Fill the holder's borrowed bytes with all bits set (NaN as float32/float64; launches only, capturable)."""
        b = self._borrowers.get(id(holder))
        if b is None:
            return
        for v in b.poison_views:
            v.fill_(-1)

    def holds(self, arr: wp.array) -> bool:
        """True if ``arr`` lies inside one of the pool's chunks (a borrowed array or a view of one)."""
        p = getattr(arr, "ptr", None)
        if p is None:
            return False
        return any(c.ptr <= p < c.ptr + c.shape[0] for c in self.chunks)

    def loans(self, holder: Any = None) -> list[Loan]:
        """Every loan (of one holder, or of all)."""
        if holder is not None:
            b = self._borrowers.get(id(holder))
            return list(b.loans) if b else []
        return [ln for b in self._borrowers.values() for ln in b.loans]

    def holder_bytes(self) -> dict[str, int]:
        """Bytes each borrower asked for (before sharing), by holder name."""
        return {self._names[k]: sum(ln.nbytes for ln in b.loans) for k, b in self._borrowers.items()}

    @property
    def nbytes(self) -> int:
        """Bytes the pool holds (its chunks)."""
        return sum(int(c.shape[0]) for c in self.chunks)

    def shared(self, a: Any, b: Any) -> bool:
        """True if two holders' loans overlap in memory (they share storage)."""
        for x in self.loans(a):
            for y in self.loans(b):
                if x.chunk == y.chunk and x.offset < y.offset + y.nbytes and y.offset < x.offset + x.nbytes:
                    return True
        return False

    def _word_view(self, ln: Loan) -> wp.array:
        """An int32 view of a loan's bytes (rounded down to whole words) for poisoning."""
        chunk = self.chunks[ln.chunk]
        words = max(1, ln.nbytes // 4)
        v = wp.array(ptr=chunk.ptr + ln.offset, dtype=wp.int32, shape=(words,), capacity=4 * words,
                     device=self.device)
        v._ref = chunk
        return v


def _aligned(n: int) -> int:
    return (n + ALIGN - 1) // ALIGN * ALIGN
