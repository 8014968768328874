"""Reading a dataset: the reader and its torch view, the streamed annotations, validate and its checks, stats, the report, previews."""
