"""Score one sub-region with a shipped SAP scorer, in numpy alone.

    python3 docs/examples/score_region.py models/weights/gridworld/sap.safetensors \
        ACTION REGION FEATURES_JSON

FEATURES_JSON is the sub-region's feature vector (`region_dim` floats). The
scorer is an MLP applied to each sub-region; its output column
`action * regions + region`, times `label_scale`, is that sub-region's share
of the step's score (the explorer's placed-agent table shows the same value).
"""

import json
import sys

import numpy as np
from safetensors import safe_open


def load(path):
    with safe_open(path, framework="np") as f:
        meta = {k: json.loads(v) for k, v in f.metadata().items()}
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    return meta, tensors


def score(meta, tensors, action, region, features):
    x = np.asarray(features, dtype=np.float32)
    n = len(meta["layers"])
    for i in range(n):
        # Linear layers are stored [d_input, d_output]: x @ W + b.
        x = x @ tensors[f"layers.{i}.weight"] + tensors[f"layers.{i}.bias"]
        if i < n - 1:
            x = np.maximum(x, 0.0)
    regions = meta["layout"]["view"]["regions"]
    return float(x[action * regions + region]) * meta["label_scale"]


if __name__ == "__main__":
    path, action, region, features = sys.argv[1:5]
    meta, tensors = load(path)
    print(score(meta, tensors, int(action), int(region), json.loads(features)))
