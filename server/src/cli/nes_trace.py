"""Per-frame reference trace of gym-super-mario-bros 7.4.0 for the NES parity test.

Reads a JSON request on stdin: {"world": 1, "stage": 1, "frames": [byte, ...]}
(one controller byte per frame, nes-py's bit order: A 1, B 2, select 4,
start 8, up 16, down 32, left 64, right 128). Steps the raw stage environment
(no wrappers) one frame per byte, resetting after each episode end, and
prints one JSON object: the info of every frame plus the speed measured.
"""

import json
import sys
import time
import warnings

warnings.filterwarnings("ignore")

from gym_super_mario_bros.smb_env import SuperMarioBrosEnv


def main() -> None:
    req = json.load(sys.stdin)
    env = SuperMarioBrosEnv(target=(req["world"], req["stage"]))
    env.reset()
    rows = []
    start = time.perf_counter()
    for byte in req["frames"]:
        _, _, done, info = env.step(byte)
        rows.append(
            [int(info["x_pos"]), int(info["y_pos"]), int(done),
             int(info["flag_get"]), int(info["life"]), int(info["time"]),
             info["status"]]
        )
        if done:
            env.reset()
    seconds = time.perf_counter() - start
    json.dump({"rows": rows, "frames_per_s": len(rows) / seconds}, sys.stdout)


main()
