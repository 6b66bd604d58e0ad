#!/usr/bin/env python3
"""Writes the training text of the DH-VLM tiny models' tokenizer to stdout: prompt text in
the layout of include/dh_vlm/model/scene_prompt.h and advice in the form of
include/dh_vlm/model/infra_advice.h with seeded random numbers (deterministic, seed 7),
followed by test/data/tokenizer/corpus.txt (a copy of the design notes: general English for
the advice sentences). Usage (from this folder):
  python3 make_corpus.py > /tmp/corpus.txt
  train_bpe --corpus /tmp/corpus.txt --vocab-size 2048 --out tokenizer.json"""
import os
import random

rng = random.Random(7)
commands = ["LEFT", "STRAIGHT", "RIGHT"]
sentences = [
    "keep the lane and hold the current speed",
    "slow down, a pedestrian is crossing ahead behind the parked truck",
    "yield to the oncoming vehicle before turning left",
    "prepare to stop, the vehicle ahead is braking",
    "turn right after the cyclist has passed",
    "an occluded car approaches from the left, reduce speed",
    "the junction is clear, proceed straight",
    "keep a safe distance to the bus in front",
    "stop at the stop line and wait for the crossing pedestrians",
    "change to the left lane to pass the stopped van",
]


def num(v, d=1):
    s = f"{v:.{d}f}"
    return "0." + "0" * d if s.lstrip("-").strip("0.") == "" else s


def head(role):
    cmd = rng.choice(commands)
    ego = (f" command: {cmd}. ego speed {num(rng.uniform(0, 20))} m/s, acceleration "
           f"{num(rng.uniform(-3, 3))} m/s2, yaw rate {num(rng.uniform(-0.5, 0.5), 2)} rad/s.")
    if role == "roadside":
        g = (f"roadside. ego pose in the roadside frame: x {num(rng.uniform(-80, 80))} m, y "
             f"{num(rng.uniform(-80, 80))} m, yaw {num(rng.uniform(-3.14, 3.14), 2)} rad.")
        return "<|im_start|>user\nrole: " + g + ego + "\nagents:"
    return "<|im_start|>user\nrole: ego." + ego + "\nagents:"


lines = []
for i in range(400):
    role = "roadside" if i % 2 == 0 else "ego"
    tail = "advise the ego vehicle." if role == "roadside" else "plan the ego trajectory."
    lines.append(head(role) + "\nlanes:\n" + tail + "<|im_end|>\n<|im_start|>assistant\n")
    if role == "roadside":
        x, y, pts = 0.0, 0.0, []
        v = rng.uniform(0, 15)
        for _ in range(10):
            x += v * 0.5
            y += rng.uniform(-0.4, 0.4)
            pts.append(f"({num(x)}, {num(y)})")
        lines.append("advice: " + rng.choice(sentences) + "\nwaypoints: " + " ".join(pts) + "<|im_end|>")
here = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(here, "..", "..", "..", "test", "data", "tokenizer", "corpus.txt")) as f:
    lines.append(f.read())
print("\n".join(lines))
