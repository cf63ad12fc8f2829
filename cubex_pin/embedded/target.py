"""Build firmware for the cube's STM32F405/407 (Cortex-M4F) with arm-none-eabi-gcc.

Public API (stable; the PIL firmware builds with it)::

    find_toolchain() -> Toolchain
        # Toolchain(gcc: str, size: str, objdump: str); raises ToolchainNotFound
        # (a SolverNotFound) naming `apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi`
    build_elf(sources: Sequence[Path], include_dirs: Sequence[Path] = (), out: Path = ..., *,
              defines: Mapping[str, str | int | None] | None = None,
              opt: str = "-O2", fp_contract: str = "off", runtime: bool = True,
              extra_flags: Sequence[str] = ()) -> Path
        # compiles and links `sources` into the ELF file `out` (objects next to it);
        # runtime=True adds firmware/startup.c, firmware/semihost.c and the linker script
        # firmware/stm32f405.ld; firmware/ is always on the include path (hal.h,
        # semihost.h); -Wall -Wextra -Werror; raises ToolchainNotFound, BuildError
    section_sizes(elf: Path) -> SizeReport
        # arm-none-eabi-size: text, data, bss; flash = text + data, ram = data + bss
    FIRMWARE_DIR: Path     # cubex_pin/embedded/firmware
    CPU_FLAGS: tuple       # -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import CubexError, SolverNotFound

#: The firmware sources shipped with the package (startup, HAL, benchmark main).
FIRMWARE_DIR = Path(__file__).resolve().parent / "firmware"
#: The linker script: 1 MB flash at 0x08000000, 128 KB SRAM at 0x20000000, 64 KB CCM.
LINKER_SCRIPT = FIRMWARE_DIR / "stm32f405.ld"
#: Start-up code and semihosting, linked into every ELF built with runtime=True.
RUNTIME_SOURCES = ("startup.c", "semihost.c")
#: Cortex-M4 with the single-precision FPU, hard-float ABI (the STM32F405/407's core).
CPU_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
#: Warnings are errors: the firmware must build clean for the target.
WARNING_FLAGS = ("-Wall", "-Wextra", "-Werror")
#: Memory budgets of the STM32F405/407 (RM0090 section 2.3): flash, SRAM + CCM.
FLASH_BUDGET_BYTES = 1024 * 1024
RAM_BUDGET_BYTES = (128 + 64) * 1024
#: SRAM alone (the linker script places .data/.bss/stack there; CCM is opt-in).
SRAM_BYTES = 128 * 1024
INSTALL_HINT = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi"
_OPT_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os")
_FP_CONTRACT = ("off", "fast")


class ToolchainNotFound(SolverNotFound):
    """arm-none-eabi-gcc (or newlib for it) is not installed."""


class BuildError(CubexError, RuntimeError):
    """Compiling or linking the firmware failed (the compiler's output is in the message)."""


@dataclass(frozen=True)
class Toolchain:
    """Paths of the GNU Arm Embedded tools."""

    gcc: str
    size: str
    objdump: str


@dataclass(frozen=True)
class SizeReport:
    """``arm-none-eabi-size`` (Berkeley format) of an ELF or object, in bytes.

    Attributes
    ----------
    text, data, bss : int
        Code + read-only data, initialized data, zero-initialized data.
    """

    text: int
    data: int
    bss: int

    @property
    def flash(self) -> int:
        """Bytes in flash: code, constants and the initial values of .data."""
        return self.text + self.data

    @property
    def ram(self) -> int:
        """Bytes of static RAM (.data + .bss), without the stack."""
        return self.data + self.bss

    def as_dict(self) -> dict[str, int]:
        """JSON-ready figures."""
        return {"text": self.text, "data": self.data, "bss": self.bss,
                "flash": self.flash, "ram": self.ram}


def find_toolchain() -> Toolchain:
    """The arm-none-eabi tools on PATH, checked to have newlib's headers.

    Raises
    ------
    ToolchainNotFound
        With the Debian packages to install.
    """
    tools = {name: shutil.which(f"arm-none-eabi-{name}") for name in ("gcc", "size", "objdump")}
    missing = [f"arm-none-eabi-{n}" for n, p in tools.items() if p is None]
    if missing:
        raise ToolchainNotFound(
            f"{', '.join(missing)} not found on PATH: the Cortex-M4F firmware cannot be "
            f"built; install the toolchain with `{INSTALL_HINT}`")
    # newlib is a separate Debian package: without it <stdint.h> fails mid-build
    proc = subprocess.run([tools["gcc"], *CPU_FLAGS, "-print-file-name=libc.a"],
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0 or not Path(proc.stdout.strip()).is_file():
        raise ToolchainNotFound(
            f"{tools['gcc']} has no C library (newlib) for {' '.join(CPU_FLAGS)}: install it "
            f"with `{INSTALL_HINT}`")
    return Toolchain(gcc=tools["gcc"], size=tools["size"], objdump=tools["objdump"])


def compile_flags(opt: str = "-O2", fp_contract: str = "off") -> list[str]:
    """The C flags of every firmware build.

    ``fp_contract="off"`` keeps a*b+c as a rounded multiply and a rounded add
    (as the host kernel, :data:`cubex_pin.mpc.compiled.DEFAULT_FLAGS`), so the
    target computes the host's float32 values bit for bit; ``"fast"`` lets GCC
    fuse them into VFMA.F32 (GCC's default outside strict ISO mode).
    """
    if opt not in _OPT_LEVELS:
        raise BuildError(f"opt = {opt!r}: expected one of {', '.join(_OPT_LEVELS)}")
    if fp_contract not in _FP_CONTRACT:
        raise BuildError(f"fp_contract = {fp_contract!r}: expected 'off' or 'fast'")
    return ["-std=c99", *CPU_FLAGS, opt, f"-ffp-contract={fp_contract}", *WARNING_FLAGS,
            "-ffunction-sections", "-fdata-sections", "-fno-common", "-g"]


def _define_flags(defines: Mapping[str, str | int | None] | None) -> list[str]:
    flags = []
    for name, value in (defines or {}).items():
        if not re.fullmatch(r"[A-Za-z_]\w*", name):
            raise BuildError(f"define {name!r}: expected a C identifier")
        flags.append(f"-D{name}" if value is None else f"-D{name}={value}")
    return flags


def _run(cmd: list[str], what: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        output = (proc.stderr or proc.stdout).strip()
        raise BuildError(f"{what} failed ({' '.join(cmd)}):\n{output}")
    return proc


def build_elf(sources: Sequence[Path], include_dirs: Sequence[Path] = (),
              out: Path | str = "firmware.elf", *,
              defines: Mapping[str, str | int | None] | None = None, opt: str = "-O2",
              fp_contract: str = "off", runtime: bool = True,
              extra_flags: Sequence[str] = ()) -> Path:
    """Compile and link C sources into a Cortex-M4F ELF.

    Parameters
    ----------
    sources : sequence of Path
        C files; with ``runtime`` the start-up code and semihosting are added.
    include_dirs : sequence of Path
        Extra ``-I`` directories (:data:`FIRMWARE_DIR` is always searched).
    out : Path
        The ELF to write; the object files go next to it (``<stem>.obj/``).
    defines : mapping, optional
        ``-DNAME=VALUE`` (``None``: ``-DNAME``).
    opt, fp_contract : str
        See :func:`compile_flags`.
    runtime : bool
        Link :data:`RUNTIME_SOURCES` with :data:`LINKER_SCRIPT`, newlib-nano,
        libm and libgcc; ``False`` only compiles (``out`` is then unused and the
        object directory is returned).
    extra_flags : sequence of str
        Appended to the compiler flags.

    Returns
    -------
    Path
        The ELF (or the object directory when ``runtime`` is False).

    Raises
    ------
    ToolchainNotFound
        If arm-none-eabi-gcc or newlib is missing.
    BuildError
        On any compiler or linker error or warning (-Werror).
    """
    tools = find_toolchain()
    out = Path(out)
    srcs = [Path(s) for s in sources]
    if runtime:
        srcs = [FIRMWARE_DIR / name for name in RUNTIME_SOURCES] + srcs
    for src in srcs:
        if not src.is_file():
            raise BuildError(f"source {src} does not exist")
    objdir = out.parent / f"{out.stem}.obj"
    objdir.mkdir(parents=True, exist_ok=True)
    flags = compile_flags(opt, fp_contract) + _define_flags(defines) + list(extra_flags)
    incs = [f"-I{d}" for d in (FIRMWARE_DIR, *map(Path, include_dirs))]
    objects = []
    for i, src in enumerate(srcs):
        obj = objdir / f"{i:02d}_{src.stem}.o"  # numbered: two main.c may coexist
        _run([tools.gcc, *flags, *incs, "-c", str(src), "-o", str(obj)], f"compiling {src.name}")
        objects.append(obj)
    if not runtime:
        return objdir
    _run([tools.gcc, *CPU_FLAGS, "-nostartfiles", "--specs=nano.specs", "-T", str(LINKER_SCRIPT),
          "-Wl,--gc-sections", f"-Wl,-Map={out.with_suffix('.map')}", "-Wl,--fatal-warnings",
          *map(str, objects), "-Wl,--start-group", "-lc", "-lm", "-lgcc", "-Wl,--end-group",
          "-o", str(out)], f"linking {out.name}")
    return out


def section_sizes(path: Path | str) -> SizeReport:
    """text, data and bss of an ELF or object file (``arm-none-eabi-size``).

    Raises
    ------
    ToolchainNotFound, BuildError
    """
    tools = find_toolchain()
    proc = _run([tools.size, "--format=berkeley", str(path)], f"sizing {path}")
    lines = [line.split() for line in proc.stdout.strip().splitlines()[1:]]
    if not lines:
        raise BuildError(f"arm-none-eabi-size printed nothing for {path}")
    # an object directory or archive may list several files: add them up
    text, data, bss = (sum(int(row[i]) for row in lines) for i in range(3))
    return SizeReport(text, data, bss)


def object_sizes(objdir: Path | str, stem: str) -> SizeReport:
    """Sizes of the object(s) in ``objdir`` built from sources named ``stem``.c."""
    objs = sorted(Path(objdir).glob(f"*_{stem}.o"))
    if not objs:
        raise BuildError(f"no object for {stem}.c in {objdir}")
    reports = [section_sizes(o) for o in objs]
    return SizeReport(*(sum(getattr(r, f) for r in reports) for f in ("text", "data", "bss")))


# ------------------------------------------------------------------ benchmark firmware
#: Prefix of the benchmark's kernel (its functions and workspace type).
BENCH_PREFIX = "cubex_bench"


def _float_literal(value: float) -> str:
    """Exact C literal of a float32 value (hexadecimal, C99 6.4.4.2)."""
    import numpy as np  # lazy: the build helpers need no numpy

    return f"{float(np.float32(value)).hex()}f"


def bench_header(states, nu: int, prefix: str = BENCH_PREFIX) -> str:
    """``bench_data.h`` for bench_main.c: the states and the kernel's entry points.

    Parameters
    ----------
    states : array_like, shape (steps, nx)
        The closed loop's states (rad, rad/s); rounded once to float32.
    nu : int
        Inputs of the kernel.
    prefix : str
        The kernel's prefix.
    """
    import numpy as np

    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[0] < 1 or not np.all(np.isfinite(states)):
        raise BuildError(f"states of shape {states.shape}: expected finite (steps, nx)")
    steps, nx = states.shape
    rows = ",\n".join("    {" + ", ".join(_float_literal(v) for v in row) + "}"
                      for row in states)
    return f"""/* Generated by cubex_pin.embedded.target.bench_header: do not edit. */
#ifndef CUBEX_BENCH_DATA_H
#define CUBEX_BENCH_DATA_H

#define BENCH_STEPS {steps}u
#define BENCH_NX {nx}
#define BENCH_NU {nu}

typedef struct {prefix}_workspace {prefix}_workspace;
int {prefix}_solve({prefix}_workspace *ws, const float x0[], float u0_out[], int *iters);
void {prefix}_init({prefix}_workspace *ws);
void *{prefix}_workspace_storage(void);

#define BENCH_WORKSPACE() {prefix}_workspace_storage()
#define BENCH_INIT(ws) {prefix}_init(({prefix}_workspace *)(ws))
#define BENCH_SOLVE(ws, x0, u0, iters) {prefix}_solve(({prefix}_workspace *)(ws), x0, u0, iters)

static const float bench_x0[BENCH_STEPS][BENCH_NX] = {{
{rows}
}};

#endif
"""


def kernel_with_storage(kernel_source: str, prefix: str = BENCH_PREFIX) -> str:
    """The generated kernel plus one statically allocated workspace (no heap on target)."""
    return kernel_source + f"""
/* Appended by cubex_pin.embedded.target: the one workspace of the firmware, in .bss. */
void *{prefix}_workspace_storage(void);
static {prefix}_workspace {prefix}_storage;
void *{prefix}_workspace_storage(void) {{ return &{prefix}_storage; }}
"""


def write_bench_sources(kernel_source: str, states, nu: int, folder: Path | str,
                        prefix: str = BENCH_PREFIX) -> list[Path]:
    """Write the kernel and bench_data.h into ``folder``; returns the C files to build.

    The list is [bench_main.c, hal_qemu.c, the kernel]; ``folder`` must be on the
    include path of :func:`build_elf`.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "bench_data.h").write_text(bench_header(states, nu, prefix))
    kernel = folder / f"{prefix}_kernel.c"
    kernel.write_text(kernel_with_storage(kernel_source, prefix))
    return [FIRMWARE_DIR / "bench_main.c", FIRMWARE_DIR / "hal_qemu.c", kernel]


def text_ranges(map_file: Path | str, object_stem: str) -> list[tuple[int, int]]:
    """[start, end) addresses of the code sections linked from ``*_<object_stem>.o``.

    Read from the linker map of :func:`build_elf` (``<elf>.map``).

    Raises
    ------
    BuildError
        If the map has no code of that object.
    """
    lines = Path(map_file).read_text().splitlines()
    pattern = re.compile(r"^\s*(0x[0-9a-f]+)\s+(0x[0-9a-f]+)\s+\S*_" + re.escape(object_stem)
                         + r"\.o$")
    ranges = []
    for prev, line in zip(lines, lines[1:]):
        # GNU ld writes a long section name on its own line, the address on the next one
        name = line.split()[0] if line.split() and line.startswith(" .") else prev.strip()
        match = pattern.match(line.replace(name, "", 1) if line.startswith(" .") else line)
        if match and name.startswith(".text"):
            start, size = int(match.group(1), 16), int(match.group(2), 16)
            if size and start:
                ranges.append((start, start + size))
    if not ranges:
        raise BuildError(f"{map_file} lists no code of {object_stem}.o")
    return sorted(ranges)
