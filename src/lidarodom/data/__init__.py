"""The dataset store and what reads and writes it: build (sources -> store), dataset (store -> pairs).

Training reads only the store; docs/store.md gives its schema.
"""

from lidarodom._lazy import lazy_exports

_EXPORTS = {
    "Store": "lidarodom.data.store",
    "StoreError": "lidarodom.data.store",
    "open_store": "lidarodom.data.store",
    "build_store": "lidarodom.data.build",
    "SequenceReport": "lidarodom.data.build",
    "PairDataset": "lidarodom.data.dataset",
    "SpecMismatchError": "lidarodom.data.dataset",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
