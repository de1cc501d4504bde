"""The one error the codec raises: a message that is not what the wire contract says."""
from somv2v.errors import SomError


class MessageError(SomError, ValueError):
    """A malformed, wrong-type or wrong-version message. The text names the field and what is wrong."""
