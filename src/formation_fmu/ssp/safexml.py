"""Safe XML for SSP files: bounded size, no DTDs or entities, no network; schema checks.

XML is parsed without DTDs, entities or network access: defusedxml rejects
DOCTYPE and entity declarations first, then lxml parses with
``resolve_entities=False, no_network=True`` (lxml keeps line numbers for the
messages).  The SSP 1.0 schemas are those shipped with fmpy.

Both checks are made once per content in a process: the SHA-256 of bytes that
passed defusedxml's check (:data:`_SAFE`) and of files found valid against a
schema (:data:`_VALID`) are kept, and the same bytes are not checked again;
bytes that differ in anything are.  Failures are not kept: they are reported
every time.  Between processes both verdicts are kept on disk
(:mod:`formation_fmu.diskcache`, kinds ``xml`` and ``valid_<schema>``): a later
process does not import defusedxml nor compile a schema for bytes that passed.
"""
import functools
import hashlib
from pathlib import Path

from .. import diskcache
from ..inputs import InputFileError, read_regular
from .errors import SSPError

#: Largest XML file read (bytes).
MAX_XML_BYTES = 64 * 2**20

_PARSER = dict(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
               huge_tree=False, remove_blank_text=False)


def local_name(el):
    """The tag of *el* without its namespace."""
    from lxml import etree      # here, not at import: a system from the disk cache parses no XML
    return etree.QName(el).localname


def namespace(el):
    """The namespace of *el*'s tag (None without one)."""
    from lxml import etree
    return etree.QName(el).namespace


#: SHA-256 of every XML text defusedxml accepted in this process (not checked again).
_SAFE = set()


def parse_xml(data, display, digest=None):
    """Parse XML *data* (bytes) safely; *display* names the file in messages.

    *digest*, the SHA-256 (hex) of *data* if the caller has it: bytes that
    passed defusedxml's check before in this process are not checked again
    (any other bytes are).

    Raises
    ------
    SSPError
        Malformed XML, a DOCTYPE or entity declaration, or a file that is too large.
    """
    if len(data) > MAX_XML_BYTES:
        raise SSPError(f"XML file of {len(data)} bytes is larger than {MAX_XML_BYTES}", display)
    digest = digest or hashlib.sha256(data).hexdigest()
    if digest not in _SAFE:
        if not diskcache.load("xml", digest):
            _defused(data, display)
            diskcache.store("xml", digest, True)
        _SAFE.add(digest)
    from lxml import etree
    try:
        root = etree.fromstring(data, etree.XMLParser(**_PARSER))
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"malformed XML: {exc.msg}", display, exc.lineno) from None
    return root.getroottree()


def _defused(data, display):
    """SSPError unless defusedxml parses *data* (no DTD, no entities, no external references)."""
    import defusedxml.ElementTree as DET
    from defusedxml import DefusedXmlException
    try:
        DET.fromstring(data, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException as exc:
        line = _line_of(data, b"<!DOCTYPE") or _line_of(data, b"<!ENTITY")
        raise SSPError(f"DTD/entity declarations are not allowed in SSP files "
                       f"(entity expansion): {exc}", display, line) from None
    except DET.ParseError as exc:
        raise SSPError(f"malformed XML: {exc}", display, getattr(exc, "position", (None,))[0]
                       ) from None


def _line_of(data, needle):
    i = data.find(needle)
    return None if i < 0 else data.count(b"\n", 0, i) + 1


def read_xml_digest(path, display):
    """``(tree, digest)``: :func:`parse_xml` of the file *path* (its size checked before it
    is read) and the SHA-256 (hex) of the bytes parsed.

    Give the digest to :func:`conforms`: a file with the same bytes is then
    validated once per process.
    """
    try:
        data = read_regular(path, MAX_XML_BYTES)
    except InputFileError as exc:
        if exc.reason.startswith("larger than"):
            raise SSPError(f"XML file larger than {MAX_XML_BYTES} bytes", display) from None
        raise SSPError(exc.reason, display) from None
    digest = hashlib.sha256(data).hexdigest()
    return parse_xml(data, display, digest), digest


@functools.lru_cache(maxsize=None)
def _schema(name):
    import fmpy
    from lxml import etree
    folder = Path(fmpy.__file__).parent / "ssp" / "schema"
    return etree.XMLSchema(etree.parse(str(folder / name)))


#: ``(schema, SHA-256 of a file's bytes)`` of every file found valid in this process.
_VALID = set()


def conforms(tree_or_element, xsd, display, report, digest=None):
    """Validate against an SSP 1.0 schema of fmpy; report each error. True if valid.

    *digest*, the SHA-256 of the bytes *tree_or_element* was parsed from
    (:func:`read_xml_digest`), skips the validation of bytes found valid
    against *xsd* before in this process; bytes that differ in anything are
    validated.  Invalid files are validated (and reported) every time.
    """
    if digest is not None and (xsd, digest) in _VALID:
        return True
    kind = "valid_" + Path(xsd).stem.replace("-", "_")
    if digest is not None and diskcache.load(kind, digest):
        _VALID.add((xsd, digest))
        return True
    schema = _schema(xsd)
    if schema.validate(tree_or_element):
        if digest is not None:
            _VALID.add((xsd, digest))
            diskcache.store(kind, digest, True)
        return True
    for e in schema.error_log:
        report(f"not valid SSP 1.0 ({xsd}): {e.message}", display, e.line)
    return False
