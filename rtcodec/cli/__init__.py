"""Command-line tools: ``rtenc``, ``rtdec``, ``rtinfo``, ``rtdemo`` (each module's ``main(argv) -> int``)."""
