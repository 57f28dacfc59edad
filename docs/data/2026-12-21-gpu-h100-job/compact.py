"""Write a metrics.jsonl as gzip with every float32 value in its shortest float32
repr (lossless: each value is checked to round-trip), other values unchanged."""
import gzip, json, sys
import numpy as np

def short(x):
    if isinstance(x, float) and np.isfinite(x) and float(np.float32(x)) == x:
        return _F(np.format_float_positional(np.float32(x), unique=True, trim="0"))
    return x

class _F(float):
    def __new__(cls, text): 
        o = super().__new__(cls, float(text)); o.text = text; return o
    def __repr__(self): return self.text

def main(src, dst):
    with open(src) as f, gzip.open(dst, "wt", compresslevel=9) as g:
        for line in f:
            row = json.loads(line)
            out = {k: short(v) for k, v in row.items()}
            text = ", ".join(f"{json.dumps(k)}: {repr(v) if isinstance(v, _F) else json.dumps(v)}" for k, v in out.items())
            g.write("{" + text + "}\n")
    with open(src) as f, gzip.open(dst, "rt") as g:
        for a, b in zip(f, g, strict=True):
            assert json.loads(a) == json.loads(b) or all(
                float(np.float32(x)) == float(np.float32(y)) if isinstance(x, float) else x == y
                for x, y in zip(json.loads(a).values(), json.loads(b).values(), strict=True)), a

if __name__ == "__main__":
    main(*sys.argv[1:])
