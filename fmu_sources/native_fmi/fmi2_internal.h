/* The fmi2 functions of fmi.c as the internal layer of an FMI 3.0 FMU (fmi3.c; compiled with
 * -DNATIVE_FMI3): declared as in fmi2Functions.h but without its export, so that the binary
 * exports only the fmi3 functions (ELF: hidden; mingw: not dllexport, and a DLL with dllexport
 * symbols exports nothing else). */
#ifndef FMI2_INTERNAL_H
#define FMI2_INTERNAL_H

#include "fmi2FunctionTypes.h"
#include "native.h"

#define fmi2Version "2.0"

NATIVE_INTERNAL fmi2GetTypesPlatformTYPE fmi2GetTypesPlatform;
NATIVE_INTERNAL fmi2GetVersionTYPE fmi2GetVersion;
NATIVE_INTERNAL fmi2SetDebugLoggingTYPE fmi2SetDebugLogging;
NATIVE_INTERNAL fmi2InstantiateTYPE fmi2Instantiate;
NATIVE_INTERNAL fmi2FreeInstanceTYPE fmi2FreeInstance;
NATIVE_INTERNAL fmi2SetupExperimentTYPE fmi2SetupExperiment;
NATIVE_INTERNAL fmi2EnterInitializationModeTYPE fmi2EnterInitializationMode;
NATIVE_INTERNAL fmi2ExitInitializationModeTYPE fmi2ExitInitializationMode;
NATIVE_INTERNAL fmi2TerminateTYPE fmi2Terminate;
NATIVE_INTERNAL fmi2ResetTYPE fmi2Reset;
NATIVE_INTERNAL fmi2GetRealTYPE fmi2GetReal;
NATIVE_INTERNAL fmi2GetIntegerTYPE fmi2GetInteger;
NATIVE_INTERNAL fmi2GetBooleanTYPE fmi2GetBoolean;
NATIVE_INTERNAL fmi2GetStringTYPE fmi2GetString;
NATIVE_INTERNAL fmi2SetRealTYPE fmi2SetReal;
NATIVE_INTERNAL fmi2SetIntegerTYPE fmi2SetInteger;
NATIVE_INTERNAL fmi2SetBooleanTYPE fmi2SetBoolean;
NATIVE_INTERNAL fmi2SetStringTYPE fmi2SetString;
NATIVE_INTERNAL fmi2GetFMUstateTYPE fmi2GetFMUstate;
NATIVE_INTERNAL fmi2SetFMUstateTYPE fmi2SetFMUstate;
NATIVE_INTERNAL fmi2FreeFMUstateTYPE fmi2FreeFMUstate;
NATIVE_INTERNAL fmi2SerializedFMUstateSizeTYPE fmi2SerializedFMUstateSize;
NATIVE_INTERNAL fmi2SerializeFMUstateTYPE fmi2SerializeFMUstate;
NATIVE_INTERNAL fmi2DeSerializeFMUstateTYPE fmi2DeSerializeFMUstate;
NATIVE_INTERNAL fmi2GetDirectionalDerivativeTYPE fmi2GetDirectionalDerivative;
NATIVE_INTERNAL fmi2SetRealInputDerivativesTYPE fmi2SetRealInputDerivatives;
NATIVE_INTERNAL fmi2GetRealOutputDerivativesTYPE fmi2GetRealOutputDerivatives;
NATIVE_INTERNAL fmi2DoStepTYPE fmi2DoStep;
NATIVE_INTERNAL fmi2CancelStepTYPE fmi2CancelStep;
NATIVE_INTERNAL fmi2GetStatusTYPE fmi2GetStatus;
NATIVE_INTERNAL fmi2GetRealStatusTYPE fmi2GetRealStatus;
NATIVE_INTERNAL fmi2GetIntegerStatusTYPE fmi2GetIntegerStatus;
NATIVE_INTERNAL fmi2GetBooleanStatusTYPE fmi2GetBooleanStatus;
NATIVE_INTERNAL fmi2GetStringStatusTYPE fmi2GetStringStatus;

#endif
