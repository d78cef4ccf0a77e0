"""The blocked reacher in 3D: a level's voxels, an MPC rollout of the hand and
the 26 sub-region scores around it, drawn with viser from a running
`sap serve` (everything comes from its JSON API; nothing is recomputed here).

    pip install viser
    sap serve                       # the explorer, on http://127.0.0.1:8080
    python web/viser/reacher_view.py --level C --method sap

then open the URL viser prints (default http://127.0.0.1:8081). The step
slider moves the hand along its rollout; the boxes around it are its
sub-regions, red where the scorer adds to the step's score of the action
taken, blue where it subtracts. `--check` builds the scene once, prints a
JSON summary and exits (the end-to-end test uses it).
"""

import argparse
import json
import sys
import urllib.error
import urllib.request

WORLD = "reacher"
# Voxels of the goal plane shown above the table.
GOAL_HEIGHT = 40


def api(server, path, body=None):
    """GET (or POST `body` as JSON to) the explorer; its errors are fatal with their message."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(server.rstrip("/") + path, data=data)
    if data is not None:
        req.add_header("content-type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=300) as r:
            return json.load(r)
    except urllib.error.HTTPError as e:
        try:
            message = json.load(e).get("message", e.reason)
        except ValueError:
            message = e.reason
        sys.exit(f"error: {path}: {e.code} {message}")
    except urllib.error.URLError as e:
        sys.exit(f"error: cannot reach the explorer at {server}: {e.reason} (is `sap serve` running?)")


def diverging(v, scale):
    """Blue (negative) through white to red (positive), for |v| up to `scale`."""
    t = max(-1.0, min(1.0, v / scale)) if scale > 0 else 0.0
    fade = int(255 * (1 - abs(t)))
    return (255, fade, fade) if t > 0 else (fade, fade, 255)


class Scene:
    """The explorer's answers for one level and rollout, turned into viser nodes."""

    def __init__(self, args):
        self.args = args
        s = args.server
        self.voxels = api(s, f"/api/levels/{args.level}/voxels?world={WORLD}")
        self.detail = api(s, f"/api/levels/{args.level}?world={WORLD}")
        body = {"world": WORLD, "level": args.level, "method": args.method, "seed": args.seed,
                "max_steps": args.steps, "candidates": 1}
        if args.samples:
            body["samples"] = args.samples
        self.rollout = api(s, "/api/rollouts", body)["rollout"]
        self.path = self.rollout["voxels"]
        side = self.voxels["side"]
        # The score map's top voxel row, from the frame's top in side-view pixels.
        px = self.detail["pixel_width"] / side
        self.frame_top = side - round(self.detail["screen"][2] / px)
        self.has_scorer = "sap" in next(w for w in api(s, "/api/worlds") if w["name"] == WORLD)["models"]

    def metres(self, v):
        return tuple((c + 0.5) * self.voxels["voxel_m"] for c in v)

    def regions(self, step):
        """The sub-region scores of the hand at `step` for the action it took there."""
        hand = self.path[step]
        row = self.frame_top - 1 - hand[2]
        if not 0 <= row < self.detail["screen"][1] / (self.detail["pixel_width"] / self.voxels["side"]):
            return None, None  # above the score map's frame
        req = {"world": WORLD, "level": self.args.level, "model": "sap", "slice": hand[0],
               "x": hand[1], "y": row}
        r = api(self.args.server, "/api/scores/regions", req)
        action = self.rollout["steps"][min(step, len(self.rollout["steps"]) - 1)]["action"]
        return r, action

    def build(self, server):
        v, m = self.voxels, self.voxels["voxel_m"]
        side = v["side"]
        boxes = [("table", [0, 0, 0], [side, side, v["table_top"]], (150, 110, 70))]
        boxes += [(f"block{i}", lo, hi, (120, 124, 140)) for i, (lo, hi) in enumerate(v["blocks"])]
        # The goal plane, drawn as high as the hand goes in practice.
        goal_top = min(side, v["table_top"] + GOAL_HEIGHT)
        boxes.append(("goal", [0, v["goal_y"], v["table_top"]], [side, v["goal_y"] + 1, goal_top], (0, 158, 115)))
        for name, lo, hi, colour in boxes:
            server.scene.add_box(
                f"/level/{name}", color=colour,
                dimensions=tuple((h - l) * m for l, h in zip(lo, hi)),
                position=tuple((l + h) / 2 * m for l, h in zip(lo, hi)),
                opacity=0.35 if name == "goal" else None)
        points = [self.metres(p) for p in self.path]
        if len(points) > 1:
            import numpy as np
            segments = np.array([[a, b] for a, b in zip(points, points[1:])], dtype=np.float32)
            server.scene.add_line_segments("/rollout/path", segments, (213, 94, 0), thickness=0.004)
        hand = server.scene.add_icosphere("/rollout/hand", radius=0.012, color=(213, 94, 0), position=points[0])
        region_boxes = []

        def show(step):
            hand.position = points[step]
            for b in region_boxes:
                b.remove()
            region_boxes.clear()
            if not self.has_scorer:
                return
            r, action = self.regions(step)
            if r is None:
                return
            scores = r["scores"][action]
            scale = max(abs(s) for s in scores) or 1.0
            block = r["side"]
            for name, s in zip(r["names"], scores):
                d = [0, 0, 0]
                for sign, axis in zip(name[::2], name[1::2]):
                    d["xyz".index(axis)] = 1 if sign == "+" else -1
                centre = [c + block * o for c, o in zip(self.path[step], d)]
                region_boxes.append(server.scene.add_box(
                    f"/rollout/regions/{name}", color=diverging(s, scale),
                    dimensions=(block * m,) * 3, position=self.metres(centre), opacity=0.45))

        show(0)
        # Look at the table's middle from behind the start, a little above.
        mid = (side / 2 * m, v["goal_y"] / 2 * m, v["table_top"] * m)
        server.initial_camera.look_at = mid
        server.initial_camera.position = (mid[0] + 0.9, mid[1] - 0.9, mid[2] + 0.7)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        return boxes, show, region_boxes


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--server", default="http://127.0.0.1:8080", help="the explorer's URL")
    p.add_argument("--level", default="A", help="a level id: A-D or an upload's")
    p.add_argument("--method", default="sap", help="a rollout method (see /api/worlds)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=400, help="the rollout's step limit")
    p.add_argument("--samples", type=int, default=0, help="MPC samples (0: the world's default)")
    p.add_argument("--port", type=int, default=8081, help="viser's port")
    p.add_argument("--check", action="store_true", help="build the scene once, print a summary, exit")
    args = p.parse_args()
    try:
        import viser
    except ImportError:
        sys.exit("error: viser is not installed (pip install viser)")

    scene = Scene(args)
    server = viser.ViserServer(host="127.0.0.1", port=args.port, verbose=not args.check)
    boxes, show, region_boxes = scene.build(server)
    r = scene.rollout
    if args.check:
        print(json.dumps({
            "level": args.level, "boxes": len(boxes), "path": len(scene.path), "steps": len(r["steps"]),
            "terminated": r["terminated"], "progress": r["result"], "regions": len(region_boxes),
            "start": scene.path[0], "end": scene.path[-1],
        }))
        server.stop()
        return
    slider = server.gui.add_slider("step", min=0, max=len(scene.path) - 1, step=1, initial_value=0)
    slider.on_update(lambda _: show(slider.value))
    server.gui.add_markdown(
        f"**{args.method}** on **{args.level}**: {len(r['steps'])} steps, progress {r['result']:.2f} m"
        f" ({'reached the goal' if r['terminated'] else 'time limit'})")
    print(f"viser at http://127.0.0.1:{args.port}/ (Ctrl-C to stop)")
    try:
        import time
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        server.stop()


if __name__ == "__main__":
    main()
