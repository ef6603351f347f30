#ifndef fmi2TypesPlatform_h
#define fmi2TypesPlatform_h

/* Standard header file to define the argument types of the functions of the
   Functional Mock-up Interface 2.0 (FMI 2.0, Modelica Association Project
   "FMI"), written from the published standard for fmu_kit's shim.

   All definitions below are the defaults required for binary FMUs on the
   platform "default". */

#define fmi2TypesPlatform "default"

typedef void*           fmi2Component;            /* Pointer to FMU instance       */
typedef void*           fmi2ComponentEnvironment; /* Pointer to FMU environment    */
typedef void*           fmi2FMUstate;             /* Pointer to internal FMU state */
typedef unsigned int    fmi2ValueReference;
typedef double          fmi2Real;
typedef int             fmi2Integer;
typedef int             fmi2Boolean;
typedef char            fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char            fmi2Byte;

#define fmi2True  1
#define fmi2False 0

#endif /* fmi2TypesPlatform_h */
