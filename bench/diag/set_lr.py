"""Set the learning rate a resumed run uses (rsl-rl restores it from the checkpoint's optimizer state, not from
config.json): python bench/diag/set_lr.py RUN_DIR/model_0.pt 2e-5"""
import sys

import torch

path, lr = sys.argv[1], float(sys.argv[2])
s = torch.load(path, weights_only=True)
for g in s["optimizer_state_dict"]["param_groups"]:
    g["lr"] = lr
torch.save(s, path)
print(f"{path}: lr {lr}")
