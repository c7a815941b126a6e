"""The SSP 1.0 names the reader and the writer share: namespaces, annotation types, file names.

Kept apart from :mod:`formation_fmu.ssp.writer` so that reading a system (a run) does
not load the writer.
"""

#: Prefix -> namespace of every SSP element the project reads or writes.
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "ffmu": "urn:formation-fmu:ssp",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
#: Annotation type of the project's experiment annotation (the step size).
EXPERIMENT_ANNOTATION = "org.formation-fmu.experiment"
#: Annotation type libcosim reads its fixed step from.
OSP_ANNOTATION = "com.opensimulationplatform"
#: Annotation type OMSimulator reads its master algorithm and step from.
OMS_ANNOTATION = "org.openmodelica"
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSV_TYPE = "application/x-ssp-parameter-set"
