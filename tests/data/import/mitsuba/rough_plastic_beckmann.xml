<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><float name="alpha" value="0.05"/>
            <rgb name="diffuse_reflectance" value="0.8, 0.3, 0.1"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.5" z="0.3"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><float name="alpha" value="0.3"/>
            <float name="int_ior" value="1.7"/><boolean name="nonlinear" value="true"/>
            <rgb name="diffuse_reflectance" value="0.2, 0.7, 0.3"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughplastic"><float name="alpha" value="0.6"/>
            <rgb name="specular_reflectance" value="0.8, 0.8, 0.6"/>
            <rgb name="diffuse_reflectance" value="0.1, 0.3, 0.9"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.7"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="10, 9.5, 9"/></emitter>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
</scene>
