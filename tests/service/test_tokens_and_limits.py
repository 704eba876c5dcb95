"""Token revocation across API processes, `token list`, and per-owner limits (429 + Retry-After)."""

from __future__ import annotations

import re
import time
from pathlib import Path

import httpx

from service.api.deps import TOKEN_CACHE_S
from tests.service.jobs import SMALL
from tests.service.svc_live import base_env, kneesim, running_service, running_services


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def test_revoked_token_stops_working_on_every_api_process_within_the_cache_time(tmp_path: Path) -> None:
    data = tmp_path / "data"
    env = base_env()
    with running_services(count=2, data_dir=data, workers=0, env=env) as (one, two):
        token = one.token("carol")
        keep = one.token("dave")
        for api in (one, two):  # both processes now hold the token in their cache
            assert httpx.get(f"{api.url}/v1/jobs", headers=_auth(token)).status_code == 200
        listing = kneesim("token", "list", "--data-dir", str(data), env=env).stdout
        (row,) = [line for line in listing.splitlines() if " carol " in line]
        token_id = int(row.split()[0])
        assert row.split()[-1] == "live"
        kneesim("token", "revoke", "--id", str(token_id), "--data-dir", str(data), env=env)
        revoked_at = time.monotonic()
        time.sleep(TOKEN_CACHE_S + 0.1)
        for api in (one, two):
            r = httpx.get(f"{api.url}/v1/jobs", headers=_auth(token))
            assert r.status_code == 401, (api.url, r.text)
            assert httpx.get(f"{api.url}/v1/jobs", headers=_auth(keep)).status_code == 200
        assert time.monotonic() - revoked_at < TOKEN_CACHE_S + 5
        listing = kneesim("token", "list", "--name", "carol", "--data-dir", str(data), env=env).stdout
        assert re.search(rf"^\s*{token_id}\s+carol\s+\w{{12}}\s+.*revoked$", listing, re.M), listing
        # Revoking it again revokes nothing: exit status 1.
        again = kneesim("token", "revoke", "--id", str(token_id), "--data-dir", str(data), env=env, check=False)
        assert again.returncode == 1 and "revoked 0 token(s)" in again.stderr


def test_request_rate_and_active_jobs_are_limited_per_owner(tmp_path: Path) -> None:
    env = base_env(KNEESIM_RATE_LIMIT_RPS="1", KNEESIM_RATE_LIMIT_BURST="3", KNEESIM_MAX_ACTIVE_JOBS="2")
    with running_service(data_dir=tmp_path / "data", workers=0, env=env) as api:
        rate, quota = api.token("rate"), api.token("quota")
        codes = [httpx.get(f"{api.url}/v1/jobs", headers=_auth(rate)).status_code for _ in range(4)]
        assert codes[:3] == [200, 200, 200] and codes[3] == 429, codes
        limited = httpx.get(f"{api.url}/v1/jobs", headers=_auth(rate))
        assert limited.status_code == 429 and int(limited.headers["retry-after"]) >= 1
        # Another owner is not affected by this one's rate.
        assert httpx.get(f"{api.url}/v1/jobs", headers=_auth(quota)).status_code == 200
        time.sleep(int(limited.headers["retry-after"]) + 0.1)
        assert httpx.get(f"{api.url}/v1/jobs", headers=_auth(rate)).status_code == 200

        def submit() -> httpx.Response:
            time.sleep(1.05)  # stay under the 1 request/s rate: only the job limit may answer 429 here
            return httpx.post(
                f"{api.url}/v1/jobs", json={"kind": "compression", "scenario": SMALL}, headers=_auth(quota)
            )

        first, second = submit(), submit()
        assert first.status_code == second.status_code == 202
        third = submit()
        assert third.status_code == 429 and int(third.headers["retry-after"]) >= 1, third.text
        assert "2 jobs queued or running" in third.json()["detail"]
        time.sleep(1.05)
        cancel = httpx.post(f"{api.url}/v1/jobs/{first.json()['id']}/cancel", headers=_auth(quota))
        assert cancel.json()["status"] == "cancelled"
        assert submit().status_code == 202
        time.sleep(1.05)
        page = httpx.get(f"{api.url}/v1/jobs?status=queued", headers=_auth(quota)).json()
        assert len(page["items"]) == 2
