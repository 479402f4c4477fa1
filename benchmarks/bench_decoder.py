"""Forward + backward of the map decoder: its convolutions direct (the published ``nn.Conv2d``) or as t4m
chooses them (the 7 x 7 one by tiled FFT on the CPU, :mod:`t4m.models.fft_conv`).

Defaults: the paper's memory (B = 1, 256 channels, 250 x 250 cells); ``--batch 2 --map 100`` is the CPU
default's. Modes, which take turns in one process (``--repeats`` rounds, each mode's median reported; freed
host memory kept for reuse in every mode, :mod:`t4m.host_memory`, so that the comparison is like for like):

- ``direct``: ``MapDecoder(conv_algorithm="direct")``, the published decoder (``model/decoder=direct``);
- ``auto``: ``MapDecoder()``, t4m's (``model/decoder=default``): the 7 x 7 convolution by FFT in float32 on
  the CPU, the direct convolution under autocast and elsewhere (the JSON line says where it ran the FFT);

in float32 and, where the device has native bf16 (``--bf16`` forces it, ``--no-bf16`` skips it), under bf16
autocast as ``trainer.precision=bf16-mixed`` runs them. Same weights and inputs in every mode.

    python benchmarks/bench_decoder.py                          # paper size
    python benchmarks/bench_decoder.py --batch 2 --map 100      # the CPU default's maps

Prints a table and, last, one JSON line: seconds per mode, ``uses_fft`` per mode, ``speedup`` = direct / auto
(float32), ``bf16_speedup`` = direct / auto under bf16 autocast, ``speedup_vs_bf16_direct`` = direct under
bf16 autocast / auto in float32.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from _record import add_record_options, emit, significant  # benchmarks/_record.py, beside this script
from workers import label  # benchmarks/workers.py, beside this script

from t4m.devices import bf16_supported
from t4m.host_memory import keep_freed_memory
from t4m.models.decoder import MapDecoder

ALGORITHMS = ("direct", "auto")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--map", type=int, default=250, help="cells a side")
    parser.add_argument("--channels", type=int, default=256, help="channels of the memory")
    parser.add_argument("--repeats", type=int, default=3, help="rounds: every mode times one step per round")
    parser.add_argument("--warmup", type=int, default=1, help="untimed steps per mode first")
    parser.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=None)
    parser.add_argument("--device", default="cpu")
    add_record_options(parser)
    args = parser.parse_args()
    device = torch.device(args.device)
    keep_freed_memory()
    with_bf16 = bf16_supported(device) if args.bf16 is None else args.bf16
    torch.manual_seed(0)
    decoders = {a: MapDecoder(args.channels, conv_algorithm=a).to(device) for a in ALGORITHMS}
    decoders["auto"].load_state_dict(decoders["direct"].state_dict())
    memory = torch.randn(args.batch, args.channels, args.map, args.map, device=device, requires_grad=True)
    modes = [(a, False) for a in ALGORITHMS] + ([(a, True) for a in ALGORITHMS] if with_bf16 else [])

    uses_fft: dict[str, bool] = {}

    def step(algorithm: str, bf16: bool) -> float:
        start = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            logits = decoders[algorithm](memory)
            uses_fft[label(algorithm, bf16)] = decoders[algorithm].layer[0].uses_fft(memory)
        logits.float().square().mean().backward()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - start

    print(
        f"map decoder, {args.batch} x {args.channels} x {args.map} x {args.map}, device {device}, "
        f"{torch.get_num_threads()} threads, {args.repeats} rounds, bf16 runs: {with_bf16}",
        flush=True,
    )
    for mode in modes:
        for _ in range(args.warmup):
            step(*mode)
    times: dict[str, list[float]] = {label(*mode): [] for mode in modes}
    for _ in range(args.repeats):
        for mode in modes:
            times[label(*mode)].append(step(*mode))
            print(f"  {label(*mode):<12} {times[label(*mode)][-1]:7.3f} s", flush=True)
    seconds = {key: significant(statistics.median(values)) for key, values in times.items()}
    print("\n| mode | median time (s) |\n|---|---|")
    for key, value in seconds.items():
        print(f"| {key} | {value:.3f} |")

    def ratio(a: str, b: str) -> float | None:
        return round(seconds[a] / seconds[b], 3) if a in seconds and b in seconds else None

    summary = {
        "device": str(device),
        "threads": torch.get_num_threads(),
        "batch": args.batch,
        "map": args.map,
        "channels": args.channels,
        "seconds": seconds,
        "uses_fft": uses_fft,
        "speedup": ratio("direct", "auto"),
        "bf16_speedup": ratio("direct_bf16", "auto_bf16"),
        "speedup_vs_bf16_direct": ratio("direct_bf16", "auto"),
    }
    emit("bench_decoder", summary, args)


if __name__ == "__main__":
    main()
