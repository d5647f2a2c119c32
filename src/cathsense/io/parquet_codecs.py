"""The Parquet codecs ``cathsense log export --parquet`` writes with (no imports, so the
CLI reads them without loading the export code).

snappy is the default: the quickest to write and to read back, and every Parquet reader
opens it (pandas, polars, duckdb, Spark, MATLAB); zstd makes the files of a recording
~1.5× smaller and writes ~10 % slower; lz4 is as quick as snappy; none is for tools that
read no codec.
"""

PARQUET_CODECS = ("snappy", "zstd", "lz4", "none")
PARQUET_COMPRESSION = "snappy"

__all__ = ["PARQUET_CODECS", "PARQUET_COMPRESSION"]
