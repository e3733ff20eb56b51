"""What every benchmark shares: a calls-per-second measure and writing the JSON result."""
import json
import time
from pathlib import Path


def rate(fn, min_time_s: float) -> float:
    """Calls per second: best of three runs of at least ``min_time_s`` each (after one warm-up call)."""
    fn()
    best = 0.0
    for _ in range(3):
        count, start = 0, time.perf_counter()
        while True:
            fn()
            count += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time_s:
                break
        best = max(best, count / elapsed)
    return best


def emit(doc, out: str | None, indent: int = 1) -> None:
    """Print the result document; also write it to ``out`` when given."""
    text = json.dumps(doc, indent=indent)
    print(text)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text + "\n")
