"""Exports hold exactly the live, not rejected labels, in the networks' form and in COCO."""

from __future__ import annotations

import io
import json
import zipfile

import httpx
import numpy as np

from tests.backend.test_annotation_api import label, nxt, seed


def test_npz_and_coco_exports(as_role: dict[str, httpx.Client]) -> None:
    sup, demo = as_role["supervisor"], as_role["demonstrator"]
    seed(sup, 4)
    made = []
    for _ in range(3):
        task = nxt(demo)["task"]
        made.append((task, label(demo, task, lead_time_s=1.5).json()))
    demo.post("/api/annotation/skip", json={"lease_token": nxt(demo)["task"]["lease_token"],
                                            "reason": "already flat"})
    undone = demo.post("/api/annotation/undo").json()  # undoes the skip
    assert undone["undone"]["kind"] == "skip"
    rejected = made[2][1]
    sup.post(f"/api/annotations/{rejected['id']}/review", json={"verdict": "rejected"})

    coco = sup.get("/api/export/coco").json()
    assert [a["id"] for a in coco["annotations"]] == [made[0][1]["id"], made[1][1]["id"]]
    first = coco["annotations"][0]
    ann = made[0][1]
    assert first["keypoints"] == [ann["left"]["x"], ann["left"]["y"], 2,
                                  ann["right"]["x"], ann["right"]["y"], 2]
    assert first["attributes"]["source"] == "human" and first["attributes"]["lead_time_s"] == 1.5
    assert coco["categories"][0]["keypoints"] == ["left", "right"]
    assert ({i["id"] for i in coco["images"]}
            == {made[0][0]["image"]["id"], made[1][0]["image"]["id"]})

    r = sup.get("/api/export/npz")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    index = json.loads(zf.read("index.json"))
    assert index["count"] == 2
    sample = np.load(io.BytesIO(zf.read(index["samples"][0]["file"])))
    assert sample["seg"].shape == (256, 256, 3) and sample["mask"].shape == (256, 256)
    (lx, ly), (rx, ry) = sample["points"]
    assert (lx, ly, rx, ry) == (ann["left"]["x"], ann["left"]["y"],
                                ann["right"]["x"], ann["right"]["y"])
    assert sample["grasp"][ly, lx] == 1 and sample["grasp"][ry, rx] == 1
    n_cands = len(made[0][0]["image"]["candidates"])
    assert sample["candidates"].sum() == n_cands
    assert (sample["seg"][sample["mask"] == 0] == 0).all()
    assert sample["mask"][ly, lx] == 1 and sample["mask"][ry, rx] == 1
