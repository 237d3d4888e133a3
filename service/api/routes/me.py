"""Who the caller is: ``GET /v1/me`` (the dashboard's "signed in as" line, ``clfarm whoami``)."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from pydantic import BaseModel, Field

from ...users import User
from ..deps import Farm, current_user, error_responses, get_farm, require_anyone

router = APIRouter(prefix="/v1/me", tags=["users"], dependencies=[Depends(require_anyone)])


class Me(BaseModel):
    user: str = Field(description="the user's name: from the tokens file, 'default' (CLFARM_TOKEN) or 'worker'")
    role: str = Field(description="client (its own jobs and assets), admin (everyone's) or worker")
    auth: bool = Field(description="false on a farm without tokens (open: everyone may do everything)")
    jobs: str = Field(description="whose jobs GET /v1/jobs lists: own, all, or none (the worker token lists none)")


@router.get("", response_model=Me, responses=error_responses(401))
def whoami(user: User = Depends(current_user), farm: Farm = Depends(get_farm)) -> Me:
    jobs = "all" if user.sees_everything else "own" if "client" in user.roles else "none"
    return Me(user=user.name, role=user.role, auth=farm.users.enabled, jobs=jobs)
