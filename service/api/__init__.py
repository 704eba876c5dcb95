"""The REST API (FastAPI): jobs, models, artifacts, health. Handlers call the job store and the queue only.

``create_app`` is imported on first use: the client (``service.client`` → ``service.api.schemas``) and the CLI's
client commands then load the response models only, not the app with its scenario registry (MuJoCo, SciPy, …).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from service.api.app import create_app

__all__ = ["create_app"]


def __getattr__(name: str) -> Any:
    if name == "create_app":
        from service.api.app import create_app

        return create_app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
