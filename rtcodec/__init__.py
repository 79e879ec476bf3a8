"""rtcodec: a rigid-transform-basis codec for animated triangle meshes (.rtb).

Public API::

    import rtcodec
    data = rtcodec.encode(animation, tol=0.01)          # bytes
    animation2 = rtcodec.decode(data, smooth=False)     # Animation
    with rtcodec.open("file.rtb") as reader:            # streaming and random access
        frame = reader[10]
    with rtcodec.open("out.rtb", "wb", faces=faces, tol=0.01) as writer:
        writer.write(frame)                             # frame by frame
"""

from .api import decode, encode, encode_to, open
from .errors import (
    ChecksumError,
    CorruptDataError,
    FrameIndexError,
    InputFileError,
    InvalidAnimationError,
    InvalidArgumentError,
    LimitExceededError,
    OutputFileError,
    RtbFormatError,
    RtcodecError,
    TruncatedError,
    UnsupportedInputError,
    UnsupportedVersionError,
)
from .format.limits import Limits
from .model import Animation, FrameSource
from .stream.decoder import Decoder
from .stream.encoder import Encoder, EncoderOptions
from .stream.inspect import inspect, list_chunks
from .stream.reader import Reader
from .stream.writer import Writer

__version__ = "0.1.0"

__all__ = [
    "encode",
    "encode_to",
    "decode",
    "open",
    "inspect",
    "list_chunks",
    "Animation",
    "FrameSource",
    "Encoder",
    "EncoderOptions",
    "Decoder",
    "Reader",
    "Writer",
    "Limits",
    "RtcodecError",
    "InvalidAnimationError",
    "InvalidArgumentError",
    "FrameIndexError",
    "InputFileError",
    "OutputFileError",
    "UnsupportedInputError",
    "RtbFormatError",
    "TruncatedError",
    "ChecksumError",
    "UnsupportedVersionError",
    "LimitExceededError",
    "CorruptDataError",
    "__version__",
]
