"""A model's constructor arguments, recorded once, as the checkpoint rebuilds it from them.

A checkpoint's meta records ``agent_kwargs`` and the loader calls ``cls(**agent_kwargs)``. Written out by hand
in each constructor, that list drifts from the signature (a new argument left out rebuilds a different model).
:func:`records_kwargs` binds the call to the signature instead, defaults filled in, and sets ``self.kwargs``.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., None])


def records_kwargs(init: F) -> F:
    """Decorate ``__init__``: after it runs, ``self.kwargs`` holds every argument by name, defaults included;
    a dict argument is copied, so a caller changing its own dict later does not change what is recorded."""
    signature = inspect.signature(init)

    @functools.wraps(init)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> None:
        bound = signature.bind(self, *args, **kwargs)
        bound.apply_defaults()
        init(self, *args, **kwargs)
        self.kwargs = {k: dict(v) if isinstance(v, dict) else v for k, v in list(bound.arguments.items())[1:]}

    return wrapper  # type: ignore[return-value]
