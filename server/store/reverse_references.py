"""The strips of a reference set seen half a turn around, read by window: the references of
a reverse run (`core.reverse`).

A stored reference set keeps only the strips a forward run needs (the front half and a
rear strip), so the reverse strips are cut from the teaching frames the set was selected
from, which the route database keeps lossless: `ReverseReferences` is a `StoreReferences`
(the same blocks, LRU and read-ahead) whose block read takes the set's frames in reverse
order from `RouteStore.teach_images` and cuts them with `core.reverse.reverse_strips`.
Reference i of the reverse route is reference N - 1 - i of the set. The strips are the
lossless crops (the forward strips are the set's lossy WebP ones): deterministic, so a
replay of a reverse run sees the pixels its run saw.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from core.params import ImageParams
from core.reverse import reverse_strips
from server.store.db import RouteStore
from server.store.references import StoreReferences


class ReverseReferences(StoreReferences):
    """The reverse strips of reference set `set_id` (see the module docstring).

    Parameters
    ----------
    store, set_id : the route database and the (forward) reference set.
    route_id : the set's route, whose teaching frames are read.
    seqs : (N,) teaching frame of each reference of the set, in the set's order.
    image : the set's image parameters (patch, template width).
    rear_fov_deg : the set's rear template width (deg; 0 without rear strips).
    height, front_width, rear_width, block, capacity, ahead : as `StoreReferences`.
    """

    def __init__(
        self,
        store: RouteStore,
        set_id: int,
        *,
        route_id: int,
        seqs: NDArray[np.int64],
        image: ImageParams,
        rear_fov_deg: float,
        height: int,
        front_width: int,
        rear_width: int = 0,
        block: int = 32,
        capacity: int = 8,
        ahead: int = 2,
    ) -> None:
        super().__init__(
            store, set_id, n_references=int(seqs.shape[0]), height=height,
            front_width=front_width, rear_width=rear_width, block=block, capacity=capacity,
            ahead=ahead,
        )
        self.route_id = route_id
        self._seqs_reversed = np.asarray(seqs, dtype=np.int64)[::-1].copy()
        self._image = image
        self._rear_fov_deg = rear_fov_deg

    def _cut(self, seqs: NDArray[np.int64]) -> NDArray[np.uint8]:
        panoramas = self.store.teach_images(self.route_id, seqs.tolist())
        front, rear = reverse_strips(panoramas, self._image, self._rear_fov_deg)
        return front if rear is None else np.concatenate([front, rear], axis=2)

    def _load(self, lo: int, hi: int) -> NDArray[np.uint8]:
        return self._cut(self._seqs_reversed[lo:hi])

    def _load_at(self, indices: NDArray[np.intp]) -> NDArray[np.uint8]:
        return self._cut(self._seqs_reversed[indices])
