#!/usr/bin/env python3
"""Replays the scene-scale step (workers/src/reconstruct/scene_scale.rs) over the votes an eval
logged, with other settings, and scores the translation each would have given.

The pipeline rescales a layout about the camera by the factor its votes agree on; refinement runs
after. Replaying the vote and rescaling each scored object's estimate about the camera by the new
factor over the old one reproduces the eval's translation AUC@0.5 m to about 0.01 point, so an
estimator can be chosen from one logged run instead of one eval per setting.

    RUST_LOG="imaginarium_workers::reconstruct::scene_scale=trace,imaginarium_workers::pipeline=debug" \
      imaginarium --log-format json eval --scenes 50 --seed 0 --min-pixels 300 \
      --perception realistic --json scores.json 2> votes.log
    python3 tests/scripts/scene_scale_replay.py votes.log scores.json [--share 0.4] \
      [--min-correction 0] [--min-votes 2]

Defaults are the pipeline's for a model's depth (DepthSource::Estimated).
"""

import argparse
import collections
import json
import math
import re

VOTE = re.compile(
    r"log_scale: ([-\d.e]+), weight: ([-\d.e]+), pixels: (\d+), "
    r"retrieval_score: ([-\d.e]+), anisotropy: ([-\d.e]+)"
)
PLAUSIBLE_LOG = 0.2  # scene_scale::PLAUSIBLE_LOG: the trace lines come before this filter


def load_votes(path):
    """Per scene seed: its votes (log scale, weight, pixels, object id) and the factor applied."""
    scenes, factor, pending = {}, {}, []
    for line in open(path, encoding="utf-8"):
        try:
            fields = json.loads(line).get("fields", {})
        except json.JSONDecodeError:
            continue
        message = fields.get("message")
        if message == "scale vote":
            pending.append(fields)
        elif message == "scene scale votes":
            votes = [
                {"log": float(m[0]), "weight": float(m[1]), "pixels": int(m[2])}
                for m in VOTE.findall(fields["votes"])
            ]
            plausible = [p for p in pending if abs(p["log_scale"]) < PLAUSIBLE_LOG]
            if len(plausible) == len(votes):
                for vote, p in zip(votes, plausible):
                    vote["object"] = p["object"]
            scenes[fields["seed"]] = votes
            pending = []
        elif message == "scene rescaled by the fitted sizes":
            factor[fields["seed"]] = fields["factor"]
    return scenes, factor


def bound_shares(weights, share):
    """scene_scale::bound_shares: the heaviest lowered to one bound, none above `share`."""
    heaviest = sorted(weights, reverse=True)
    if not heaviest or heaviest[0] <= share * sum(heaviest):
        return weights
    bound = heaviest[-1]
    for k in range(1, len(heaviest)):
        if share * k >= 1:
            break
        c = share * sum(heaviest[k:]) / (1 - share * k)
        if heaviest[k] <= c <= heaviest[k - 1]:
            bound = c
            break
    return [min(w, bound) for w in weights]


def estimate(votes, share, min_correction, min_votes, shortfall_px=0.5, min_evidence=0.5):
    usable = sorted(
        (v["log"] + shortfall_px / math.sqrt(max(v["pixels"], 1)), v["weight"])
        for v in votes
        if v["weight"] > 0 and math.isfinite(v["log"])
    )
    if len(usable) < min_votes or sum(w for _, w in usable) < min_evidence:
        return 1.0
    weights = bound_shares([w for _, w in usable], share)
    total = sum(weights)
    below = kept_sum = kept_weight = 0.0
    for (log_scale, _), w in zip(usable, weights):
        start, below = below, below + w
        kept = max(min(below, 0.75 * total) - max(start, 0.25 * total), 0.0)
        kept_sum += kept * log_scale
        kept_weight += kept
    centre = kept_sum / kept_weight if kept_weight > 0 else 0.0
    return math.exp(centre) if abs(centre) > min_correction else 1.0


def auc(errors, threshold=0.5, steps=200):
    n = len(errors)
    return 100 * sum(
        sum(1 for e in errors if e < threshold * (k - 0.5) / steps) / n for k in range(1, steps + 1)
    ) / steps


def replay(scores, scenes, applied, **settings):
    """Translation AUC@0.5 m (%) with the scenes rescaled as `settings` would have."""
    new = {seed: estimate(votes, **settings) for seed, votes in scenes.items()}
    errors = []
    for o in scores["objects"]:
        error = o["translation_error"]
        if not o.get("recovered") or not math.isfinite(error) or o.get("range_offset_m") is None:
            errors.append(error if o.get("recovered") else math.inf)
            continue
        k = applied.get(o["seed"], 1.0) / new.get(o["seed"], 1.0)
        offset, along = o["translation_offset"], o["range_offset_m"]
        across2 = max(sum(x * x for x in offset) - along * along, 0.0)
        along_new = (o["distance_m"] + along) * k - o["distance_m"]
        errors.append(math.sqrt(across2 * k * k + along_new * along_new))
    return auc(errors)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("votes_log")
    parser.add_argument("scores_json")
    parser.add_argument("--share", type=float, default=0.4, help="largest share of one vote")
    parser.add_argument("--min-correction", type=float, default=0.005)
    parser.add_argument("--min-votes", type=int, default=2)
    a = parser.parse_args()
    scenes, applied = load_votes(a.votes_log)
    scores = json.load(open(a.scores_json, encoding="utf-8"))
    logged = scores["rows"]["all"]["translation_auc_05"] * 100
    same = replay(scores, scenes, applied, share=a.share, min_correction=a.min_correction, min_votes=a.min_votes)
    print(f"{len(scenes)} scenes; the eval's translation {logged:.2f} %")
    print(
        f"replayed: share {a.share}, min correction {a.min_correction}, min votes {a.min_votes}: "
        f"{same:.2f} %"
    )
    per_scene = collections.Counter(len(v) for v in scenes.values())
    print("votes per scene:", dict(sorted(per_scene.items())))


if __name__ == "__main__":
    main()
