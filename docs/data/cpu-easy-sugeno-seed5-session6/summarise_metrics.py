"""One line per (every STEP-th) iteration of a 1-run metrics.jsonl(.gz|.xz): outcome,
fuzzy R, action std, |mean|, lr, the three KLs and the feature carrying kl_normalizer.
    PYTHONPATH=. python summarise_metrics.py metrics.jsonl.xz [STEP]"""
import gzip, json, lzma, sys
from fars_jax.env import observation_feature_names
names = observation_feature_names()
opener = {".gz": gzip.open, ".xz": lzma.open}.get(sys.argv[1][-3:], open)
with opener(sys.argv[1], "rt") as f:
    rows = [json.loads(l) for l in f]
step = int(sys.argv[2]) if len(sys.argv) > 2 else 5
for r in rows[::step] + rows[-1:]:
    f = int(r["kl_normalizer_feature"])
    print("it %3d gates %.2f succ %.2f coll %s len %5.0f ret %6.1f R %.3f std %.2f |mu| %.2f lr %.1e kl %.4f kli %.4f kln %.4f top %s %.4f" % (
        r["iteration"], r["gates_passed"] or 0, r["success_rate"] or 0, "%.2f" % r["collision"] if r["collision"] is not None else "-", r["episode_length"] or 0,
        r["episode_return"] or 0, r["reward/vd"] / 0.05, r["policy_std"], r["policy_mean_abs"], r["learning_rate"], r["kl"], r["kl_iteration"],
        r["kl_normalizer"], names[f], r["kl_normalizer_feature_kl"]))
