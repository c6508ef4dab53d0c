"""GET /metrics (app/services/metrics.py): for a signed-in admin, or the metrics token from loopback."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response, status

from app.api.deps import Services, principal_from_token
from app.auth import Principal
from app.services.metrics import CONTENT_TYPE, Refused, ServiceMetrics, check_access

router = APIRouter()


# sync: the scrape reads the database (run counts), in the threadpool, never on the event loop
@router.get("/metrics", include_in_schema=False)
def metrics(request: Request) -> Response:
    svc: Services = request.app.state.services
    collector: ServiceMetrics = request.app.state.metrics

    def principal(token: str) -> Principal:
        user = principal_from_token(svc, token)
        request.state.principal = user
        return user

    try:
        check_access(
            request.headers.get("authorization", ""),
            request.client.host if request.client else None,
            svc.settings.metrics_token,
            principal,
        )
    except Refused as exc:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status_code == status.HTTP_401_UNAUTHORIZED else None
        raise HTTPException(exc.status_code, exc.reason, headers=headers) from None
    return Response(collector.render(), media_type=CONTENT_TYPE, headers={"Cache-Control": "no-store"})
