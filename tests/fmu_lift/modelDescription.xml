<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="lift" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
  description="pump, line, poppet, single-acting cylinder, mass, relief valve (tests/fmu_lift/lift.c)"
  generationTool="cc" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="lift" canHandleVariableCommunicationStepSize="true"
    canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="1"/>
    <Unit name="rpm"><BaseUnit rad="1" s="-1" factor="0.10471975511965977"/></Unit>
    <Unit name="bar"><BaseUnit kg="1" m="-1" s="-2" factor="100000"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="m2"><BaseUnit m="2"/></Unit>
    <Unit name="m3"><BaseUnit m="3"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
    <Unit name="m3/(s.Pa)"><BaseUnit kg="-1" m="4" s="1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="N.m.s/rad"><BaseUnit kg="1" m="2" s="-1" rad="-1"/></Unit>
    <Unit name="W"><BaseUnit kg="1" m="2" s="-3"/></Unit>
    <Unit name="J"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="m3/rev"><BaseUnit m="3" rad="-1" factor="0.15915494309189535"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="pump.n_ref" valueReference="0" causality="input" variability="continuous" description="pump speed command"><Real unit="rpm" start="0" min="-4500" max="4500"/></ScalarVariable>
    <ScalarVariable name="valve.cmd" valueReference="1" causality="input" variability="continuous" description="poppet command, open above 0.5"><Real unit="1" start="0" min="0" max="1"/></ScalarVariable>
    <ScalarVariable name="pump.n" valueReference="10" causality="output" variability="continuous" initial="calculated"><Real unit="rpm"/></ScalarVariable>
    <ScalarVariable name="pump.torque" valueReference="11" causality="output" variability="continuous" initial="calculated"><Real unit="N.m"/></ScalarVariable>
    <ScalarVariable name="line.p" valueReference="12" causality="output" variability="continuous" initial="calculated"><Real unit="bar"/></ScalarVariable>
    <ScalarVariable name="cyl.p" valueReference="13" causality="output" variability="continuous" initial="calculated"><Real unit="bar"/></ScalarVariable>
    <ScalarVariable name="cyl.x" valueReference="14" causality="output" variability="continuous" initial="calculated"><Real unit="m"/></ScalarVariable>
    <ScalarVariable name="cyl.v" valueReference="15" causality="output" variability="continuous" initial="calculated"><Real unit="m/s"/></ScalarVariable>
    <ScalarVariable name="pump.P_shaft" valueReference="16" causality="output" variability="continuous" initial="calculated"><Real unit="W"/></ScalarVariable>
    <ScalarVariable name="E_shaft" valueReference="17" causality="output" variability="continuous" initial="calculated"><Real unit="J"/></ScalarVariable>
    <ScalarVariable name="E_hyd" valueReference="18" causality="output" variability="continuous" initial="calculated"><Real unit="J"/></ScalarVariable>
    <ScalarVariable name="E_pot" valueReference="19" causality="output" variability="continuous" initial="calculated"><Real unit="J"/></ScalarVariable>
    <ScalarVariable name="relief.q" valueReference="20" causality="output" variability="continuous" initial="calculated"><Real unit="m3/s"/></ScalarVariable>
    <ScalarVariable name="pump.Vth" valueReference="30" causality="parameter" variability="fixed" initial="exact"><Real unit="m3/rev" start="13.3e-6" min="0"/></ScalarVariable>
    <ScalarVariable name="pump.eta_vol" valueReference="31" causality="parameter" variability="fixed" initial="exact"><Real unit="1" start="0.95" min="0" max="1"/></ScalarVariable>
    <ScalarVariable name="pump.Tv" valueReference="32" causality="parameter" variability="fixed" initial="exact"><Real unit="N.m.s/rad" start="0.017265" min="0"/></ScalarVariable>
    <ScalarVariable name="line.V" valueReference="33" causality="parameter" variability="fixed" initial="exact"><Real unit="m3" start="0.3e-3" min="1e-6"/></ScalarVariable>
    <ScalarVariable name="fluid.Be" valueReference="34" causality="parameter" variability="fixed" initial="exact"><Real unit="Pa" start="1400e6" min="1e6"/></ScalarVariable>
    <ScalarVariable name="fluid.p_min" valueReference="35" causality="parameter" variability="fixed" initial="exact"><Real unit="Pa" start="-0.9e5" max="0"/></ScalarVariable>
    <ScalarVariable name="valve.Q_nom" valueReference="36" causality="parameter" variability="fixed" initial="exact"><Real unit="m3/s" start="6.666666666666667e-4" min="0"/></ScalarVariable>
    <ScalarVariable name="valve.dp_nom" valueReference="37" causality="parameter" variability="fixed" initial="exact"><Real unit="Pa" start="2.3478e5" min="1"/></ScalarVariable>
    <ScalarVariable name="valve.p_lam" valueReference="38" causality="parameter" variability="fixed" initial="exact"><Real unit="Pa" start="5000" min="1"/></ScalarVariable>
    <ScalarVariable name="valve.tau" valueReference="39" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="0.03" min="1e-4"/></ScalarVariable>
    <ScalarVariable name="relief.p_crack" valueReference="40" causality="parameter" variability="tunable" initial="exact"><Real unit="Pa" start="200e5" min="1e5" max="400e5"/></ScalarVariable>
    <ScalarVariable name="relief.k_open" valueReference="41" causality="parameter" variability="fixed" initial="exact"><Real unit="m3/(s.Pa)" start="6.666666666666667e-10" min="0"/></ScalarVariable>
    <ScalarVariable name="relief.Q_max" valueReference="42" causality="parameter" variability="fixed" initial="exact"><Real unit="m3/s" start="1e-3" min="0"/></ScalarVariable>
    <ScalarVariable name="cyl.A" valueReference="43" causality="parameter" variability="fixed" initial="exact"><Real unit="m2" start="0.0028" min="1e-6"/></ScalarVariable>
    <ScalarVariable name="cyl.V0" valueReference="44" causality="parameter" variability="fixed" initial="exact"><Real unit="m3" start="0.5e-3" min="0"/></ScalarVariable>
    <ScalarVariable name="cyl.V_min" valueReference="45" causality="parameter" variability="fixed" initial="exact"><Real unit="m3" start="0.05e-3" min="1e-7"/></ScalarVariable>
    <ScalarVariable name="cyl.L" valueReference="46" causality="parameter" variability="fixed" initial="exact"><Real unit="m" start="1.82" min="0.01"/></ScalarVariable>
    <ScalarVariable name="cyl.b" valueReference="47" causality="parameter" variability="fixed" initial="exact"><Real unit="N.s/m" start="5500" min="0"/></ScalarVariable>
    <ScalarVariable name="cyl.Fc" valueReference="48" causality="parameter" variability="fixed" initial="exact"><Real unit="N" start="0.01" min="0"/></ScalarVariable>
    <ScalarVariable name="load.payload" valueReference="49" causality="parameter" variability="tunable" initial="exact"><Real unit="kg" start="920" min="0" max="10000"/></ScalarVariable>
    <ScalarVariable name="load.rest" valueReference="50" causality="parameter" variability="fixed" initial="exact" description="tare + piston + further equivalent mass"><Real unit="kg" start="2127.15" min="0"/></ScalarVariable>
    <ScalarVariable name="env.g" valueReference="51" causality="parameter" variability="fixed" initial="exact"><Real unit="m/s2" start="9.80665" min="0"/></ScalarVariable>
    <ScalarVariable name="init.x0" valueReference="52" causality="parameter" variability="fixed" initial="exact"><Real unit="m" start="0" min="0"/></ScalarVariable>
    <ScalarVariable name="solver.h_int" valueReference="53" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="2e-6" min="1e-8" max="1e-3"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3"/><Unknown index="4"/><Unknown index="5"/><Unknown index="6"/>
      <Unknown index="7"/><Unknown index="8"/><Unknown index="9"/><Unknown index="10"/>
      <Unknown index="11"/><Unknown index="12"/><Unknown index="13"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/><Unknown index="4"/><Unknown index="5"/><Unknown index="6"/>
      <Unknown index="7"/><Unknown index="8"/><Unknown index="9"/><Unknown index="10"/>
      <Unknown index="11"/><Unknown index="12"/><Unknown index="13"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
