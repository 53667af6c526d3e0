<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="TrivialReference"
  guid="{5d3c1b7e-2f4a-4c1e-9a77-0b1e2c3d4e5f}"
  description="Trivial stateless FMI 2.0 CS FMU (y = u) used to prove the uvms-zmp importer test harness and as the speed baseline"
  generationTool="uvms-zmp tests/reference_fmu (hand-written)"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="TrivialReference"
    canHandleVariableCommunicationStepSize="true"
    canBeInstantiatedOnlyOncePerProcess="false"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false"/>
  <LogCategories>
    <Category name="logStatusError" description="Errors"/>
    <Category name="logCalls" description="Function calls"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="u" valueReference="1" causality="input" variability="continuous" description="input"><Real start="0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="calculated" description="y = u"><Real/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="positive" valueReference="3" causality="output" variability="discrete" initial="calculated" description="1 when u &gt; 0"><Integer/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="mode" valueReference="4" causality="parameter" variability="fixed" initial="exact" description="unused fixed parameter (gives the harness a fixed parameter to probe)"><Integer start="0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="3" dependencies="1"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="3" dependencies="1"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
