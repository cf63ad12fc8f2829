"""Cycles from emulated instruction counts: the Cortex-M4 CPI model and its sources.

QEMU counts instructions, not cycles (it models no pipeline, no flash wait
states).  A solve's cycles on the cube's STM32F407 at 168 MHz are estimated as
instructions x CPI, with the CPI bounded from the published timing:

* ARM, *Cortex-M4 Technical Reference Manual* r0p1 (DDI 0439B), section 3.3.1
  "Cortex-M4 instructions", Table 3-1: data processing 1 cycle; LDR 2 (N+1 for N
  pipelined neighbours); STR 1-2; LDM/STM/PUSH/POP 1+N; MUL 1, MLA 2; SDIV/UDIV
  2-12; a taken branch 1+P, P = 1-3 cycles of pipeline refill.
* Same manual, section 7.2.3 "FPU instruction set", Table 7-1: VADD/VSUB/VMUL/VABS/
  VNEG/VCMP/VCVT 1 cycle; VMLA/VMLS/VFMA/VFMS 3; VDIV/VSQRT 14; VLDR/VSTR 2;
  VLDM/VSTM/VPUSH/VPOP 1+N; VMOV/VMRS 1 (2 for a register pair).
* ST, *RM0090* Rev 19, section 3.5.1, Table 10: 5 flash wait states at 168 MHz
  (2.7-3.6 V); section 3.5.2: the ART accelerator (128-bit prefetch buffer,
  64 x 128-bit instruction cache, 8 x 128-bit data cache) hides them for
  sequential code and cached loops (ST: "0-wait state execution from Flash").

:data:`CPI_RANGE` (1.0 to 1.6) is the a-priori range: 1.0 is the single-issue
bound (every instruction takes at least one cycle, no wait state); 1.6 is the
rule-of-thumb upper figure for FPU code run from flash that the task set (not a
vendor number).  The better-founded range is :func:`cpi_from_mix`: the TRM's
best and worst cycles per class, weighted by the kernel's dynamic instruction
mix (:func:`mix_from_trace`, from QEMU's execution log), the worst case also
paying the 5 flash wait states on every taken branch.  Not modelled: data loads
of the kernel's constant arrays from flash missing the 8-line data cache (up to
5 cycles per 16-byte line), which copying the arrays to SRAM or CCM avoids.
All figures are estimates from an emulator, not measurements on the board.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import ParameterError

#: The STM32F407VG's maximum core clock (Hz) (RM0090 section 6.2; datasheet, "Features").
CLOCK_HZ = 168e6
#: The controller's sampling period (s): T_s = 16 ms (thesis, Section 6.3.3).
TS_S = 0.016
#: CPI bounds of the estimates (cycles per instruction), see the module docstring.
CPI_RANGE = (1.0, 1.6)
#: Flash wait states at 168 MHz, 2.7-3.6 V (RM0090 Table 10).
FLASH_WAIT_STATES = 5

#: Cortex-M4 cycles per instruction class: (best, worst), TRM Tables 3-1 and 7-1.
#: "best" assumes pipelined loads/stores, not-taken branches, folded IT, no wait state;
#: "worst" the unpipelined figure, P = 3 refill for a taken branch, SDIV 12.
CLASS_CYCLES: dict[str, tuple[float, float]] = {
    "alu": (1.0, 1.0),           # MOV, ADD, SUB, CMP, AND, shifts, UXTB, ...
    "mul": (1.0, 2.0),           # MUL 1, MLA/MLS 2
    "div": (2.0, 12.0),          # SDIV/UDIV (early termination)
    "load": (1.0, 2.0),          # LDR/LDRB/LDRH/LDRD(2-3): N+1 pipelined, else 2
    "store": (1.0, 2.0),         # STR*: 1 pipelined, 2 alone
    "multi": (2.0, 5.0),         # LDM/STM/PUSH/POP: 1+N; N ~ 1-4 here
    "branch_not_taken": (1.0, 1.0),
    "branch_taken": (2.0, 4.0),  # 1+P, P = 1..3
    "it": (0.0, 1.0),            # IT: folded onto a neighbour or 1 cycle
    "vfp_simple": (1.0, 1.0),    # VADD/VSUB/VMUL/VABS/VNEG/VCMP/VCVT/VMOV reg
    "vfp_mac": (3.0, 3.0),       # VMLA/VMLS/VNMLA/VNMLS/VFMA/VFMS/VFNMA/VFNMS
    "vfp_div": (14.0, 14.0),     # VDIV/VSQRT
    "vfp_load": (1.0, 2.0),      # VLDR: pipelined or 2
    "vfp_store": (1.0, 2.0),     # VSTR
    "vfp_multi": (2.0, 5.0),     # VLDM/VSTM/VPUSH/VPOP: 1+N
    "vfp_transfer": (1.0, 2.0),  # VMOV core<->FP, VMRS
    "other": (1.0, 2.0),         # NOP, barriers, BKPT (outside the kernel)
}


@dataclass(frozen=True)
class CycleEstimate:
    """Instructions converted to cycles and time with a CPI range.

    Attributes
    ----------
    instructions : float
    cpi_low, cpi_high : float
    clock_hz : float
    period_s : float
        The control period to compare with (T_s).
    """

    instructions: float
    cpi_low: float
    cpi_high: float
    clock_hz: float = CLOCK_HZ
    period_s: float = TS_S

    @property
    def cycles(self) -> tuple[float, float]:
        """(low, high) cycles."""
        return self.instructions * self.cpi_low, self.instructions * self.cpi_high

    @property
    def time_ms(self) -> tuple[float, float]:
        """(low, high) time at :attr:`clock_hz` (ms)."""
        lo, hi = self.cycles
        return 1e3 * lo / self.clock_hz, 1e3 * hi / self.clock_hz

    @property
    def period_fraction(self) -> tuple[float, float]:
        """(low, high) share of the control period."""
        lo, hi = self.time_ms
        return lo / (1e3 * self.period_s), hi / (1e3 * self.period_s)

    @property
    def fits(self) -> str:
        """"yes" (even the high estimate fits T_s), "no" (even the low one does not),
        "maybe" otherwise."""
        lo, hi = self.period_fraction
        return "yes" if hi <= 1.0 else ("no" if lo > 1.0 else "maybe")

    def as_dict(self) -> dict[str, float | str]:
        """JSON-ready figures."""
        (clo, chi), (tlo, thi), (flo, fhi) = self.cycles, self.time_ms, self.period_fraction
        return {"instructions": self.instructions, "cpi_low": self.cpi_low,
                "cpi_high": self.cpi_high, "cycles_low": clo, "cycles_high": chi,
                "ms_low": tlo, "ms_high": thi, "period_fraction_low": flo,
                "period_fraction_high": fhi, "fits_period": self.fits}


def estimate(instructions: float, cpi: tuple[float, float] = CPI_RANGE, *,
             clock_hz: float = CLOCK_HZ, period_s: float = TS_S) -> CycleEstimate:
    """A :class:`CycleEstimate` for an instruction count.

    Raises
    ------
    ParameterError
        For a negative count, a CPI range not 0 < low <= high, or a non-positive
        clock or period.
    """
    lo, hi = cpi
    if not instructions >= 0:
        raise ParameterError(f"instructions = {instructions}: expected >= 0")
    if not 0 < lo <= hi:
        raise ParameterError(f"CPI range ({lo}, {hi}): expected 0 < low <= high")
    if not (clock_hz > 0 and period_s > 0):
        raise ParameterError(f"clock_hz = {clock_hz}, period_s = {period_s}: expected > 0")
    return CycleEstimate(float(instructions), float(lo), float(hi), clock_hz, period_s)


def cpi_from_mix(mix: Mapping[str, int], *, taken_branch_flash_miss: bool = True
                 ) -> tuple[float, float]:
    """(best, worst) CPI of a dynamic instruction mix with :data:`CLASS_CYCLES`.

    Parameters
    ----------
    mix : mapping of class -> count
        Executed instructions per class of :data:`CLASS_CYCLES`.
    taken_branch_flash_miss : bool
        Worst case only: every taken branch also misses the ART instruction cache
        and waits :data:`FLASH_WAIT_STATES` cycles (the sequential prefetch hides
        the rest).

    Raises
    ------
    ParameterError
        For an unknown class or an empty mix.
    """
    unknown = set(mix) - set(CLASS_CYCLES)
    if unknown:
        raise ParameterError(f"instruction classes {sorted(unknown)}: expected some of "
                             f"{', '.join(CLASS_CYCLES)}")
    total = sum(mix.values())
    if total <= 0:
        raise ParameterError("the instruction mix is empty: expected executed instructions")
    best = sum(n * CLASS_CYCLES[c][0] for c, n in mix.items())
    worst = sum(n * CLASS_CYCLES[c][1] for c, n in mix.items())
    if taken_branch_flash_miss:
        worst += FLASH_WAIT_STATES * mix.get("branch_taken", 0)
    return best / total, worst / total


# ------------------------------------------------------------------ dynamic instruction mix
_CONDS = "eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al"
_INSN_RE = re.compile(r"^0x([0-9a-f]+):\s+([0-9a-f]{4}(?: [0-9a-f]{4})?)\s{2,}(\S+)\s*(.*)$")
_TRACE_RE = re.compile(r"^Trace \d+: (0x[0-9a-f]+) \[[0-9a-f]+/([0-9a-f]+)/")
_BRANCH_RE = re.compile(rf"^(?:b|bl|blx|bx)(?:{_CONDS})?$|^cbn?z$")
_CORE_REG_RE = re.compile(r"\b(?:r\d+|sb|sl|fp|ip|sp|lr|pc|apsr_nzcv)\b")
_VFP_MAC = {"vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"}


def trace_args(log: Path | str, ranges: Sequence[tuple[int, int]]) -> list[str]:
    """QEMU options that log every executed block whose address is in ``ranges``.

    ``in_asm`` disassembles each translated block once, ``exec`` logs each
    execution, ``nochain`` makes QEMU log chained blocks too; ``-dfilter``
    keeps the log to the kernel's code.
    """
    spec = ",".join(f"{a:#x}+{b - a:#x}" for a, b in ranges)
    return ["-d", "in_asm,exec,nochain", "-dfilter", spec, "-D", str(log)]


def classify(mnemonic: str, operands: str) -> str:
    """The :data:`CLASS_CYCLES` class of a Thumb-2/VFP instruction as QEMU prints it."""
    base = mnemonic.split(".")[0]
    if _BRANCH_RE.match(base):
        return "branch"  # taken or not: decided from the next executed block
    if re.fullmatch(r"it[te]{0,3}", base):
        return "it"
    stem = re.sub(rf"(?:{_CONDS})$", "", base) if len(base) > 3 else base
    if stem.startswith("v"):
        if stem in _VFP_MAC:
            return "vfp_mac"
        if stem in ("vdiv", "vsqrt"):
            return "vfp_div"
        if stem == "vldr":
            return "vfp_load"
        if stem == "vstr":
            return "vfp_store"
        if stem.startswith(("vldm", "vstm", "vpush", "vpop")):
            return "vfp_multi"
        if stem in ("vmrs", "vmsr") or (stem == "vmov" and _CORE_REG_RE.search(operands)):
            return "vfp_transfer"
        return "vfp_simple"
    if stem.startswith(("ldm", "stm", "push", "pop")):
        return "multi"
    if stem.startswith("ldr"):
        return "load"
    if stem.startswith("str"):
        return "store"
    if stem in ("mul", "muls", "mla", "mls", "smull", "umull", "smlal", "umlal"):
        return "mul"
    if stem in ("sdiv", "udiv"):
        return "div"
    if stem in ("nop", "dsb", "dmb", "isb", "bkpt", "wfi", "wfe", "svc", "mrs", "msr",
                "cpsid", "cpsie"):
        return "other"
    return "alu"


def mix_from_trace(log: Path | str) -> Counter:
    """Executed instructions per class, from a QEMU log written with :func:`trace_args`.

    Each ``Trace`` line is one execution of a translated block, identified by its
    host code address; its ``IN:`` listing precedes its first execution.  A
    block ending in a branch counts it as taken when the next executed block
    does not start right after it.  Blocks left
    by an exception midway are counted whole (the kernel raises none).

    Raises
    ------
    ParameterError
        If the log lists no executed block.
    """
    by_host: dict[str, list[tuple[int, int, str]]] = {}  # translated code -> [(pc, size, cls)]
    mix: Counter = Counter()
    current: list[tuple[int, int, str]] | None = None  # the listing just read
    pending: int | None = None  # fall-through pc of a block-ending branch
    with open(log, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("IN:"):
                current = []
                continue
            m = _INSN_RE.match(line)
            if m and current is not None:
                size = len(m.group(2).replace(" ", "")) // 2
                current.append((int(m.group(1), 16), size, classify(m.group(3), m.group(4))))
                continue
            t = _TRACE_RE.match(line)
            if not t:
                continue
            # a block's first execution follows its listing; later ones name the same host
            # code address (icount may translate shorter variants at the same guest pc)
            if current:
                by_host[t.group(1)] = current
            current = None
            pc = int(t.group(2), 16)
            if pending is not None:
                mix["branch_not_taken" if pc == pending else "branch_taken"] += 1
                pending = None
            for ipc, size, cls in by_host.get(t.group(1), ()):
                if cls == "branch":
                    pending = ipc + size
                else:
                    mix[cls] += 1
    if pending is not None:
        mix["branch_taken"] += 1  # the last branch left the filtered range: taken
    if not mix:
        raise ParameterError(f"{log}: no executed instruction logged")
    return mix
