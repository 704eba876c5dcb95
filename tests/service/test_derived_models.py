"""Calibrate once, reuse (issue 10 item 5): a succeeded meniscus-calibration (or ligaments-from-envelope) job
stores the model spec its scenario wrote as a new model of the job's owner; jobs then run against that model id.

Real `kneesim serve` with a worker. The stored spec is compared with the artifact the scenario wrote (the worker
stores that file; mesh paths are kept relative to the data dir, as for uploads).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import httpx
import pytest

from schemas import KneeModelSpec
from service.client import KneesimClient
from service.worker.runner import resolve_model_paths
from sim.geometry.smith2019 import convert
from tests.service.jobs import SMALL
from tests.service.svc_live import REPO, LiveService, kneesim

# Rest (the default knee's tibia origin in the femur frame, mm), 4 mm anterior, 4 mm posterior with 3° varus. The
# tibia at the femur's origin (all zeros) would sit 22.6 mm up inside the femur: every bundle then reads 15–35 %
# shorter than at rest and the derived knee's compression pulled the tibia through the femur (it "succeeded"
# before the penetration guard's bone check).
_REST_MM = (-1.01, 3.61, -22.615)
ENVELOPE = {
    "format": "csv",
    "text": (
        "time_s,flexion_deg,tibia_x_mm,tibia_y_mm,tibia_z_mm,tibia_rx_deg,tibia_ry_deg,tibia_rz_deg,"
        "patella_x_mm,patella_y_mm,patella_z_mm,patella_rx_deg,patella_ry_deg,patella_rz_deg\n"
        + "".join(
            f"{t},0,{_REST_MM[0]},{_REST_MM[1] + dy},{_REST_MM[2]},0,{varus},0,0,0,0,0,0,0\n"
            for t, dy, varus in ((0, 0.0, 0), (1, 4.0, 0), (2, -4.0, 3))
        )
    ),
}


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _artifact_json(c: KneesimClient, job_id: str, name: str) -> dict[str, Any]:
    (item,) = [a for a in c.artifacts(job_id=job_id) if a.name == name]
    r = c._http.get(item.url)  # the same authenticated session
    r.raise_for_status()
    data: dict[str, Any] = r.json()
    return data


def _isolated(service: LiveService, model_id: str, job_id: str, owner: str) -> None:
    """Another owner sees neither the model nor the job, and cannot run against it."""
    other = service.token(f"not-{owner}")
    assert httpx.get(f"{service.url}/v1/models/{model_id}", headers=_auth(other)).status_code == 404
    assert httpx.get(f"{service.url}/v1/jobs/{job_id}", headers=_auth(other)).status_code == 404
    listing = httpx.get(f"{service.url}/v1/models", headers=_auth(other)).json()
    assert model_id not in {m["id"] for m in listing["items"]}
    r = httpx.post(
        f"{service.url}/v1/jobs",
        json={"kind": "compression", "model_id": model_id, "scenario": SMALL},
        headers=_auth(other),
    )
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "model_id"], r.text


def test_ligament_envelope_job_stores_its_knee_model_for_reuse(service: LiveService, alice: str) -> None:
    with service.client(alice) as c:
        before = {m.id for m in c.list_models(limit=200).items}
        job = c.wait(
            # factor 0.97: this envelope spans ±4 mm and 3° only; the thesis's 0.85 is for a full laxity envelope,
            # over which the bundles stretch ~18 % (with it the bundles here would be pre-strained 10–17 % at rest)
            job_id=c.submit_job(kind="ligaments-from-envelope", scenario={"envelope": ENVELOPE, "factor": 0.97}).id,
            timeout_s=600,
        )
        assert job.status == "succeeded", job.error
        model_id = job.calibrated_model_id
        assert model_id is not None and model_id not in before
        stored = c.get_model(model_id=model_id)
        assert stored.source_job_id == job.id and stored.parts == {}
        # Exactly the file the scenario wrote, and it differs from the knee it was made from (new lengths).
        written = _artifact_json(c, job.id, "knee_model.json")
        assert stored.spec.model_dump(mode="json") == written
        assert KneeModelSpec.model_validate(written) != KneeModelSpec()
        listed = {m.id: m for m in c.list_models(limit=200).items}
        assert listed[model_id].source_job_id == job.id and listed[model_id].geometry == "parametric"
        assert set(listed) - before == {model_id}
        lines = kneesim("model", "list", env=service.cli_env(alice)).stdout.splitlines()
        assert f"{model_id}\tparametric\t{job.id}\t{stored.name}" in lines
        # Other kinds store nothing.
        plain = c.wait(job_id=c.submit_job(kind="compression", scenario=SMALL).id, timeout_s=600)
        assert plain.status == "succeeded" and plain.calibrated_model_id is None
        # The stored model runs.
        rerun = c.wait(job_id=c.submit_job(kind="compression", model_id=model_id, scenario=SMALL).id, timeout_s=600)
        assert rerun.status == "succeeded", rerun.error
        assert rerun.model_id == model_id
    _isolated(service, model_id, job.id, "alice")


@pytest.mark.smith
def test_mesh_knee_calibrated_once_then_reused(service: LiveService, smith2019: Path, tmp_path: Path) -> None:
    """Runs on the session's service as an owner no other test uses ("carol"); a service of its own would
    check nothing more and cost a start-up and a cold worker process (~15 s)."""
    spec_file = tmp_path / "smith.json"
    spec_file.write_text(convert(folder=smith2019).model_dump_json())
    calibration = json.loads((REPO / "scripts" / "smoke" / "meniscus-calibration.json").read_text())["scenario"]
    # The smoke spec's 4 mm FE mesh (and a 3 mm one) has no vertex in a Smith medial horn element's 2.1 mm arc:
    # refused naming fe_element_size_mm (sim/calibration/meniscus_case.py); 2 mm clamps both horns.
    calibration["fe_element_size_mm"] = 2.0
    token = service.token("carol")
    upload = kneesim("model", "upload", str(spec_file), env=service.cli_env(token), timeout=600)
    source_id = upload.stdout.strip().splitlines()[-1]
    with service.client(token) as c:
        source = c.get_model(model_id=source_id)
        job = c.wait(
            job_id=c.submit_job(kind="meniscus-calibration", model_id=source_id, scenario=calibration).id,
            timeout_s=900,
        )
        assert job.status == "succeeded", job.error
        model_id = job.calibrated_model_id
        assert model_id is not None and model_id != source_id
        stored = c.get_model(model_id=model_id)
        assert stored.source_job_id == job.id
        assert stored.parts == source.parts  # the same uploaded meshes
        written = _artifact_json(c, job.id, "calibrated_model.json")
        stored_spec = stored.spec.model_dump(mode="json")
        # Paths as uploads keep them (relative to the data dir); resolved on this host, the artifact itself.
        assert stored_spec["geometry"]["parts"] == source.spec.model_dump(mode="json")["geometry"]["parts"]
        assert resolve_model_paths(model_spec=stored_spec, data_dir=service.data_dir) == written
        # The calibration changed the medial links (the side it calibrated) and nothing else of the knee.
        assert stored.spec.meniscus.medial.link != source.spec.meniscus.medial.link
        assert stored.spec.model_copy(update={"meniscus": source.spec.meniscus}) == source.spec
        rerun = c.wait(job_id=c.submit_job(kind="compression", model_id=model_id, scenario=SMALL).id, timeout_s=900)
        assert rerun.status == "succeeded", rerun.error
    _isolated(service, model_id, job.id, "carol")
