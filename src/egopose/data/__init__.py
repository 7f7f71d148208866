"""Typed samples and readers of the synthetic datasets (format: docs/dataset.md)."""

from egopose.data.reader import (
    FIELDS,
    SPLIT_SIDES,
    DatasetError,
    Sample,
    SampleBatch,
    SequenceArrays,
    SyntheticDataset,
    TorchFrames,
    collate_samples,
    dataset_statistics,
    load_manifest,
)

__all__ = [
    "FIELDS",
    "SPLIT_SIDES",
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
