"""An experience's strips read by window from the route database (issue 18).

`ExperienceReferences` is a `StoreReferences` (the same blocks, LRU and read-ahead, memory
flat with route length) whose block read takes the strips of experience `experience_id`
(`RouteStore.experience_images`) instead of a reference set's. Its reference i shows the
place of the aligned reference set's reference i (`core.experiences`); stored as the set's
strips are, front | rear in one image.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from server.store.db import RouteStore
from server.store.references import StoreReferences


class ExperienceReferences(StoreReferences):
    """The strips of experience `experience_id` (see the module docstring).

    Parameters
    ----------
    store, experience_id : the route database and the experience.
    n_references, height, front_width, rear_width, block, capacity, ahead : as
        `StoreReferences` (the aligned reference set's shapes).
    """

    def __init__(
        self,
        store: RouteStore,
        experience_id: int,
        *,
        n_references: int,
        height: int,
        front_width: int,
        rear_width: int = 0,
        block: int = 32,
        capacity: int = 8,
        ahead: int = 2,
    ) -> None:
        super().__init__(
            store, experience_id, n_references=n_references, height=height,
            front_width=front_width, rear_width=rear_width, block=block, capacity=capacity,
            ahead=ahead,
        )  # fmt: skip
        self.experience_id = experience_id

    def _load(self, lo: int, hi: int) -> NDArray[np.uint8]:
        return self.store.experience_images(self.experience_id, lo, hi)

    def _load_at(self, indices: NDArray[np.intp]) -> NDArray[np.uint8]:
        return self.store.experience_images_at(self.experience_id, indices.tolist())
