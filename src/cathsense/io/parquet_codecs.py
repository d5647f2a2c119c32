"""The Parquet codecs ``cathsense log export --parquet`` writes with (no imports, so the
CLI reads them without loading the export code).

snappy is the default: the quickest to write and to read back, and every Parquet reader
opens it (pandas, polars, duckdb, Spark, MATLAB); zstd makes the files of a recording
~2.4× smaller (numbers are written without a dictionary, which zstd makes up for and
snappy does not) for ~10–30 % more CPU; lz4 is as quick as snappy; none is for tools
that read no codec (it keeps the dictionary for every column: its only compression).
"""

PARQUET_CODECS = ("snappy", "zstd", "lz4", "none")
PARQUET_COMPRESSION = "snappy"

__all__ = ["PARQUET_CODECS", "PARQUET_COMPRESSION"]
