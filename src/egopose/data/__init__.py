"""Typed samples and readers of the synthetic datasets (format: docs/dataset.md)."""

from egopose.data.dataset import FIELDS, SPLIT_SIDES, SyntheticDataset, TorchFrames
from egopose.data.manifest import DamagedSequenceError, DatasetError, load_manifest
from egopose.data.samples import Sample, SampleBatch, collate_samples
from egopose.data.sequence_arrays import SequenceArrays
from egopose.data.statistics import dataset_statistics

__all__ = [
    "FIELDS",
    "SPLIT_SIDES",
    "DamagedSequenceError",
    "DatasetError",
    "Sample",
    "SampleBatch",
    "SequenceArrays",
    "SyntheticDataset",
    "TorchFrames",
    "collate_samples",
    "dataset_statistics",
    "load_manifest",
]
