"""Who may change or delete a label: the annotator who made it, and nobody in their name.

The rule, the same on every route that changes or deletes a label (PUT, DELETE, and any
route added later that mutates one): the request names its annotator (``annotator`` in
the body, or ``?annotator=`` where there is no body), the name must not be blank (a 422,
refused before the handler), and it must be the label's annotator (a 403 otherwise).  The
stored label keeps its annotator: no request rewrites whose label it is.

This attributes, it does not authenticate: the API token (``server.security``) says who may
write at all; the annotator's name says whose label a write may touch, so one person's
label cannot be overwritten or deleted by a request that names someone else or no one.
"""

from __future__ import annotations

from typing import Annotated, Protocol

from fastapi import HTTPException, Query, status

ANNOTATOR_MAX = 100
ANNOTATOR_PATTERN = r"\S"  # at least one character that is not a space (JSON Schema: a search)

AnnotatorQuery = Annotated[
    str,
    Query(
        min_length=1,
        max_length=ANNOTATOR_MAX,
        pattern=ANNOTATOR_PATTERN,
        description="your annotator name: only the label's own annotator may change or delete it",
    ),
]


class OwnedLabel(Protocol):
    id: int | None
    annotator: str


def require_label_owner(label: OwnedLabel, annotator: str | None) -> None:
    """Raise 403 unless ``annotator`` (the request's, stripped) is ``label``'s annotator."""
    acting = (annotator or "").strip()
    if not acting:  # (the request models refuse a blank name first; this keeps the rule whole)
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail="annotator: name the annotator whose label this is",
        )
    if acting != label.annotator:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail=f"label {label.id} is {label.annotator!r}'s, not {acting!r}'s: "
            "only its annotator may change or delete it",
        )
